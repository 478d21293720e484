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
