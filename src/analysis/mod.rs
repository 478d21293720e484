//! Analysis over the same simulation: exact sensitivities (dual numbers), identification of
//! the robot and its sensors from logs (maximum likelihood, Fisher information), and
//! experiment design.

pub mod check;
pub mod design;
pub mod identify;
pub mod sensitivity;
