//! DDPM's noise schedule: NoMaD's squared-cosine betas over `K` discrete steps.
//!
//! Levels name the noise of a sample: level 0 is clean data (`ᾱ = 1`), level `k + 1` the
//! sample after the forward step of timestep `k` (`ᾱ_k`, the cumulative product of
//! `1 - β_0 .. 1 - β_k`). The network is queried at timestep `k`, i.e. at level `k + 1`.

use crate::error::{BaselineError, Result};

/// The betas and their cumulative products for `K` steps, in `f64`.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseSchedule {
    betas: Vec<f64>,
    alpha_bars: Vec<f64>,
}

/// The largest beta, as diffusers caps the cosine schedule's last step.
pub const MAX_BETA: f64 = 0.999;

impl NoiseSchedule {
    /// The squared-cosine schedule of Nichol and Dhariwal (diffusers'
    /// `squaredcos_cap_v2`, which NoMaD uses with `K = 10`):
    /// `β_k = min(1 - ᾱ((k + 1) / K) / ᾱ(k / K), 0.999)` with
    /// `ᾱ(s) = cos²((s + 0.008) / 1.008 · π / 2)`.
    pub fn squared_cosine(steps: usize) -> Result<Self> {
        if steps == 0 {
            return Err(BaselineError::config("train_steps", "must be >= 1"));
        }
        let alpha_bar = |s: f64| {
            ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        let betas: Vec<f64> = (0..steps)
            .map(|k| {
                let (s0, s1) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
                (1.0 - alpha_bar(s1) / alpha_bar(s0)).min(MAX_BETA)
            })
            .collect();
        let alpha_bars = betas
            .iter()
            .scan(1.0, |prod, b| {
                *prod *= 1.0 - b;
                Some(*prod)
            })
            .collect();
        Ok(Self { betas, alpha_bars })
    }

    /// `K`, the number of timesteps.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// `β_0 .. β_{K-1}`.
    pub fn betas(&self) -> &[f64] {
        &self.betas
    }

    /// `ᾱ_0 .. ᾱ_{K-1}` (diffusers' `alphas_cumprod`): the signal kept at levels `1 ..= K`.
    pub fn alpha_bars(&self) -> &[f64] {
        &self.alpha_bars
    }

    /// `β_k` of timestep `k < K` (callers check `k`).
    pub(crate) fn beta(&self, k: usize) -> f64 {
        self.betas[k]
    }

    /// `ᾱ` at `level` (`0 ..= K`, callers check it): 1 at level 0, `ᾱ_{level - 1}` above.
    pub(crate) fn alpha_bar(&self, level: usize) -> f64 {
        match level {
            0 => 1.0,
            l => self.alpha_bars[l - 1],
        }
    }

    /// The network's time input for timestep `k`: `k / K`, which the UNet's sinusoidal
    /// embedding (scale 10) turns into NoMaD's integer timestep for `K = 10`.
    pub fn time_input(&self, k: usize) -> f32 {
        (k as f64 / self.steps() as f64) as f32
    }

    /// `S + 1` levels from `K` down to 0 for an `S`-step sampler, evenly spaced and
    /// rounded ("trailing" spacing: the first step always starts from pure noise, so a
    /// one-step sampler denoises from level `K`; diffusers' old default would start it at
    /// the least noisy timestep). `S = K` visits every level.
    pub fn levels(&self, sampler_steps: usize) -> Result<Vec<usize>> {
        let k = self.steps();
        if sampler_steps == 0 || sampler_steps > k {
            return Err(BaselineError::config(
                "sampler.steps",
                format!("must be between 1 and the {k} training steps, got {sampler_steps}"),
            ));
        }
        Ok((0..=sampler_steps)
            .map(|i| ((k * (sampler_steps - i)) as f64 / sampler_steps as f64).round() as usize)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn squared_cosine_matches_the_closed_form() {
        let s = NoiseSchedule::squared_cosine(10).unwrap();
        assert_eq!(s.steps(), 10);
        // ᾱ at level l is the cosine's ratio ᾱ(l / K) / ᾱ(0) wherever no beta was capped.
        let f = |x: f64| {
            ((x + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
                .cos()
                .powi(2)
        };
        for l in 0..10 {
            let expected = f(l as f64 / 10.0) / f(0.0);
            assert!((s.alpha_bar(l) - expected).abs() < 1e-12, "level {l}");
        }
        // The last beta is capped; ᾱ falls monotonically to nearly 0.
        assert_eq!(s.beta(9), MAX_BETA);
        assert!(s.alpha_bar(10) < 1e-3 && s.alpha_bar(10) > 0.0);
        assert!((1..=10).all(|l| s.alpha_bar(l) < s.alpha_bar(l - 1)));
        assert!(NoiseSchedule::squared_cosine(0).is_err());
    }

    #[test]
    fn alphas_cumprod_are_diffusers_values() {
        // diffusers 0.11.1, DDPMScheduler(10, beta_schedule="squaredcos_cap_v2").alphas_cumprod,
        // recomputed in Python from its betas_for_alpha_bar (max_beta 0.999).
        let expected = [
            0.9720927371,
            0.8987059206,
            0.7869105112,
            0.6474782111,
            0.4938435904,
            0.3408096398,
            0.2031214741,
            0.0940456127,
            0.0240917241,
            2.40917e-05,
        ];
        let s = NoiseSchedule::squared_cosine(10).unwrap();
        for (k, (a, e)) in s.alpha_bars().iter().zip(expected).enumerate() {
            assert!(
                (a - e).abs() < 1e-9 * e.max(1e-3) / 1e-3,
                "k {k}: {a} vs {e}"
            );
        }
    }

    #[test]
    fn levels_start_from_noise_and_end_clean() {
        let s = NoiseSchedule::squared_cosine(10).unwrap();
        assert_eq!(s.levels(1).unwrap(), [10, 0]);
        assert_eq!(s.levels(5).unwrap(), [10, 8, 6, 4, 2, 0]);
        assert_eq!(s.levels(10).unwrap(), (0..=10).rev().collect::<Vec<_>>());
        assert_eq!(s.levels(3).unwrap(), [10, 7, 3, 0]);
        assert!(s.levels(0).is_err() && s.levels(11).is_err());
    }
}
