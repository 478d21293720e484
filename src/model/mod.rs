//! The model of the robot and its world, the seed's equations one function each: the planner
//! (quintic splines with S-curve time scaling), the world (bounds and obstacles), the robot
//! (saturation, motor lag, slip, kinematics), the estimator (dead reckoning or EKF) and the
//! physical parameters they are built from (by name, for derivatives).

pub mod estimator;
pub mod params;
pub mod planner;
pub mod robot;
pub mod sensors;
pub mod world;

use estimator::Estimator;
use robot::Robot;
use sensors::Sensors;

/// The models one tick runs ([`crate::sim::tick`]), over a scalar: the plant's robot and
/// sensors, and the onboard estimator.
#[derive(Debug, Clone, Copy)]
pub struct Models<'a, T = f64> {
    pub robot: &'a Robot<T>,
    pub sensors: &'a Sensors<T>,
    pub estimator: &'a Estimator<T>,
}
