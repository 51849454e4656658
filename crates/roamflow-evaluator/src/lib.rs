//! # roamflow-evaluator
//!
//! RoamFlow's trajectory evaluator (the paper's Section III-B, Eqs. 5–9): a target score
//! built from clearance and smoothness, an MLP head that learns to predict it from the
//! visual latent C_t and a candidate trajectory, and the selection of the best of N
//! candidates (or a random one, the paper's ablation; or, not in the paper, the medoid of
//! the best scored, [`select_consensus`]). [`navdp`] holds the labels of
//! NavDP's critic, for that baseline.
//!
//! The crate knows nothing of the world: clearance comes in through the
//! [`ClearanceField`] trait (any `Fn([f32; 2]) -> f32` works), which the root package
//! implements with the simulator's distance field.
//!
//! ## Quick start
//!
//! ```
//! use burn::tensor::{Device, Tensor};
//! use roamflow_evaluator::*;
//!
//! // Target scores: a corridor 1.2 m wide along +x, two candidates of 8 waypoints.
//! let corridor = |p: [f32; 2]| 0.6 - p[1].abs();
//! let straight: Vec<f32> = (1..=8).flat_map(|k| [0.25 * k as f32, 0.0]).collect();
//! let drifting: Vec<f32> = (1..=8).flat_map(|k| [0.25 * k as f32, 0.06 * k as f32]).collect();
//! let targets = target_scores(&[straight, drifting].concat(), 8, &corridor, &TargetConfig::default())?;
//! assert!(targets[0] > targets[1]);
//!
//! // The head scores them (untrained here) and the best one is selected.
//! let device = Device::flex();
//! let head = EvaluatorConfig { cond_dim: 16, ..EvaluatorConfig::default() }.init(&device)?;
//! let cond = Tensor::<2>::zeros([1, 16], &device);
//! let trajectories = Tensor::<4>::zeros([1, 2, 8, 2], &device);
//! let scores = head.forward(cond, trajectories)?;
//! let choice = select_best(&scores.into_data().try_to_vec::<f32>().unwrap())?;
//! assert!(choice.index < 2);
//! # Ok::<(), EvaluatorError>(())
//! ```

pub mod error;
pub mod head;
pub mod navdp;
pub mod select;
pub mod target;

pub use error::{EvaluatorError, Result};
pub use head::{EvaluatorConfig, EvaluatorHead, EvaluatorLoss};
pub use navdp::{NavDpLabelConfig, navdp_labels, rotate_about_start};
pub use select::{Selection, select_best, select_consensus, select_random, spearman};
pub use target::{ClearanceField, ScoreParts, TargetConfig, target_score, target_scores};
