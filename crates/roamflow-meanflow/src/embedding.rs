//! Sinusoidal embeddings of the two MeanFlow times.
//!
//! The network sees two times. The MeanFlow authors found `(t, t - r)` best (their Table 1;
//! both official implementations wrap the net as `u(z, t, h = t - r)`), with `(r, t)` close
//! behind; [`TimeInput`] selects either. Each time gets its own sinusoidal embedding and the
//! two are concatenated (as in the official CIFAR U-Net), then the model's own MLP mixes them.

use serde::{Deserialize, Serialize};

use crate::dual::{self, Dual};
use crate::error::{MeanFlowError, Result};

/// Which pair of times the network is given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum TimeInput {
    /// `(t, t - r)`: the time and the interval length (MeanFlow's best; the default).
    #[default]
    TAndInterval,
    /// `(r, t)`: both ends of the interval.
    RAndT,
}

/// How the two times are embedded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TimeEmbeddingConfig {
    /// Which pair of times is embedded. Default [`TimeInput::TAndInterval`].
    pub input: TimeInput,
    /// Width of the sinusoidal embedding of *each* time (even). Default 64.
    pub dim: usize,
    /// Times in `[0, 1]` are multiplied by this before the sinusoids, so the fastest
    /// frequency is `scale` radians per unit time. Default 10: NoMaD's 10-step DDPM embeds
    /// the integer steps 0..9, the same range. Larger values make `u` oscillate in `t`, and
    /// MeanFlow's target `v - (t - r) du/dt` inherits that: on the toy problem scale 100
    /// gave 1-step samples 4x farther from the data than scales 1–30 (docs/results.md,
    /// section roamflow-meanflow).
    pub scale: f32,
    /// Longest period of the sinusoids, in scaled units. Default 10 000.
    pub max_period: f32,
}

impl Default for TimeEmbeddingConfig {
    fn default() -> Self {
        Self {
            input: TimeInput::TAndInterval,
            dim: 64,
            scale: 10.0,
            max_period: 10_000.0,
        }
    }
}

impl TimeEmbeddingConfig {
    /// The default embedding with `dim` sinusoids per time.
    pub fn with_dim(dim: usize) -> Self {
        Self {
            dim,
            ..Self::default()
        }
    }

    /// Width of the embedding of both times together (`2 * dim`).
    pub fn output_dim(&self) -> usize {
        2 * self.dim
    }

    /// Checks the values; `prefix` names the field path in errors.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if self.dim < 2 || !self.dim.is_multiple_of(2) {
            return Err(MeanFlowError::config(
                format!("{prefix}.dim"),
                format!("must be an even number >= 2, got {}", self.dim),
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(MeanFlowError::config(
                format!("{prefix}.scale"),
                format!("must be positive and finite, got {}", self.scale),
            ));
        }
        if !(self.max_period.is_finite() && self.max_period > 1.0) {
            return Err(MeanFlowError::config(
                format!("{prefix}.max_period"),
                format!("must be finite and > 1, got {}", self.max_period),
            ));
        }
        Ok(())
    }

    /// Embeds `(r, t)` as `[B, 2 * dim]`, carrying tangents.
    pub fn embed(&self, r: Dual<1>, t: Dual<1>) -> Dual<2> {
        let (a, b) = match self.input {
            TimeInput::TAndInterval => {
                let h = t.clone() - r;
                (t, h)
            }
            TimeInput::RAndT => (r, t),
        };
        dual::cat(
            vec![
                dual::sinusoidal(a, self.dim, self.scale, self.max_period),
                dual::sinusoidal(b, self.dim, self.scale, self.max_period),
            ],
            1,
        )
    }
}
