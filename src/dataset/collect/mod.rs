//! Collecting expert demonstrations: scenes, episodes, Hybrid A* plans, rendered frames.

mod config;
mod demos;
mod order;
mod outcome;
mod scene;
#[cfg(test)]
mod tests;
mod workers;

pub use config::{CollectConfig, StartState};
pub use demos::{recovery_start, unstuck};
pub use outcome::CollectSummary;
pub use workers::collect;
