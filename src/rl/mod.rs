//! The reinforcement-learning view of a simulation: one environment ([`env::Env`]: spaces,
//! actions, rewards, resets) and many stepped together into caller-owned buffers
//! ([`batch::Batch`]).

pub mod batch;
pub mod env;
pub(crate) mod pool;
