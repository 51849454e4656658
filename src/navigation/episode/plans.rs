//! Each followed plan against the path driven after it ([`PlanError`]), and their summary
//! ([`PlanSummary`]).
//!
//! A decision's trajectory is a promise about where the robot will be `stride`, `2·stride`,
//! ... control steps later. When the learned agent drives, the gap between that promise
//! and the path measures how well its plans are executed (tracking, replanning). When the
//! expert drives and the learned agent only proposes (`navigate --methods roamflow-shadow`),
//! the gap is the policy's imitation error at the expert's own states, with the
//! deployment's images, subgoals and localization: the closed-loop counterpart of the
//! offline ADE, free of compounding error.

use roamflow_world::{Pose2, wrap_angle};
use serde::{Deserialize, Serialize};

use super::stats::median;
use crate::actions::to_robot_frame;
use crate::navigation::agent::Snapshot;

/// One followed plan scored against the path the robot drove after the decision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanError {
    /// Control step of the decision.
    pub step: usize,
    /// Mean distance between the followed plan's waypoints and the robot's positions at
    /// their times, in the decision's robot frame, metres.
    pub ade_m: f32,
    /// The same at the last waypoint, metres.
    pub fde_m: f32,
    /// The smallest ADE among the decision's candidates (what a perfect selection would
    /// have followed), metres.
    pub best_ade_m: f32,
    /// Angle between the followed plan's direction and the path's, both taken from the
    /// robot to the horizon's middle waypoint, degrees (0 to 180). `None` where either
    /// moves less than [`MIN_DIRECTION_M`] (a turn in place has no direction).
    pub direction_off_deg: Option<f32>,
    /// How far the path turned from the decision to the horizon's middle waypoint's time,
    /// degrees (0 to 180; 0 in files written before this field existed).
    #[serde(default)]
    pub path_turn_deg: f32,
}

/// Displacements shorter than this (metres) have no direction for
/// [`PlanError::direction_off_deg`].
pub const MIN_DIRECTION_M: f32 = 0.1;

/// The errors of every plan in `plans` whose horizon ends within the path `poses` (one
/// pose per control step from the episode's start, as the benchmark traces it); a plan
/// cut short by the episode's end is left out. `stride` is the control steps between
/// waypoints; 0 (an agent that plans no waypoints) gives none.
pub fn plan_errors(plans: &[Snapshot], stride: usize, poses: &[Pose2]) -> Vec<PlanError> {
    if stride == 0 {
        return Vec::new();
    }
    let mut out = Vec::new();
    for plan in plans {
        let Some(followed) = plan.candidates.get(plan.chosen) else {
            continue;
        };
        let horizon = followed.len();
        if horizon == 0 || plan.step + horizon * stride >= poses.len() {
            continue;
        }
        let origin = poses[plan.step];
        let path: Vec<[f32; 2]> = (1..=horizon)
            .map(|k| to_robot_frame(origin, poses[plan.step + k * stride]))
            .collect();
        let ade = |w: &[[f32; 2]]| {
            let n = w.len().min(path.len()).max(1);
            w.iter().zip(&path).map(|(a, b)| gap(*a, *b)).sum::<f32>() / n as f32
        };
        let middle = horizon.div_ceil(2) - 1;
        let then = poses[plan.step + (middle + 1) * stride];
        out.push(PlanError {
            step: plan.step,
            ade_m: ade(followed),
            fde_m: gap(followed[horizon - 1], path[horizon - 1]),
            best_ade_m: plan
                .candidates
                .iter()
                .map(|c| ade(c))
                .fold(f32::INFINITY, f32::min),
            direction_off_deg: direction_between(followed[middle], path[middle]),
            path_turn_deg: wrap_angle(then.yaw - origin.yaw).abs().to_degrees(),
        });
    }
    out
}

fn gap(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn direction_between(a: [f32; 2], b: [f32; 2]) -> Option<f32> {
    let long_enough = |p: [f32; 2]| p[0].hypot(p[1]) >= MIN_DIRECTION_M;
    (long_enough(a) && long_enough(b)).then(|| {
        wrap_angle(a[1].atan2(a[0]) - b[1].atan2(b[0]))
            .abs()
            .to_degrees()
    })
}

/// The plans of a set of episodes against the paths driven after them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanSummary {
    /// Plans scored (decisions whose horizon ended within their episode).
    pub plans: usize,
    /// Mean [`PlanError::ade_m`], metres.
    pub ade_m_mean: f64,
    /// Median [`PlanError::ade_m`], metres.
    pub ade_m_median: f64,
    /// Mean [`PlanError::fde_m`], metres.
    pub fde_m_mean: f64,
    /// Mean [`PlanError::best_ade_m`], metres.
    pub best_ade_m_mean: f64,
    /// Median [`PlanError::direction_off_deg`] over the plans that have one, degrees.
    pub direction_off_deg_median: Option<f64>,
    /// Share of the plans with a direction that point more than 30° off the path's.
    pub direction_off_30_share: Option<f64>,
}

/// The edges of [`PlanSummary::by_turn`]'s bins, degrees of [`PlanError::path_turn_deg`].
pub const TURN_BIN_EDGES_DEG: [f32; 3] = [20.0, 45.0, 90.0];

impl PlanSummary {
    /// The summaries of `errors` split by how far the path turned
    /// ([`PlanError::path_turn_deg`]) at [`TURN_BIN_EDGES_DEG`]: `(lower, upper, summary)`
    /// per bin that has plans, the last bin open-ended (`upper` infinite).
    pub fn by_turn<'a>(
        errors: impl IntoIterator<Item = &'a PlanError>,
    ) -> Vec<(f32, f32, PlanSummary)> {
        let errors: Vec<&PlanError> = errors.into_iter().collect();
        let mut edges = vec![0.0];
        edges.extend(TURN_BIN_EDGES_DEG);
        edges.push(f32::INFINITY);
        edges
            .windows(2)
            .filter_map(|w| {
                let inside = errors
                    .iter()
                    .copied()
                    .filter(|e| e.path_turn_deg >= w[0] && e.path_turn_deg < w[1]);
                Self::of(inside).map(|s| (w[0], w[1], s))
            })
            .collect()
    }

    /// The summary of `errors`; `None` when there are none.
    pub fn of<'a>(errors: impl IntoIterator<Item = &'a PlanError>) -> Option<Self> {
        let errors: Vec<&PlanError> = errors.into_iter().collect();
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        let mean = |f: fn(&PlanError) -> f32| errors.iter().map(|e| f(e) as f64).sum::<f64>() / n;
        let mut ade: Vec<f64> = errors.iter().map(|e| e.ade_m as f64).collect();
        let mut directions: Vec<f64> = errors
            .iter()
            .filter_map(|e| e.direction_off_deg.map(f64::from))
            .collect();
        Some(Self {
            plans: errors.len(),
            ade_m_mean: mean(|e| e.ade_m),
            ade_m_median: median(&mut ade).expect("not empty"),
            fde_m_mean: mean(|e| e.fde_m),
            best_ade_m_mean: mean(|e| e.best_ade_m),
            direction_off_30_share: (!directions.is_empty()).then(|| {
                directions.iter().filter(|&&d| d > 30.0).count() as f64 / directions.len() as f64
            }),
            direction_off_deg_median: median(&mut directions),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight drive along +x at 0.05 m a step.
    fn straight(steps: usize) -> Vec<Pose2> {
        (0..=steps)
            .map(|k| Pose2::new(0.05 * k as f32, 0.0, 0.0))
            .collect()
    }

    fn plan(step: usize, candidates: Vec<Vec<[f32; 2]>>, chosen: usize) -> Snapshot {
        Snapshot {
            step,
            candidates,
            chosen,
        }
    }

    #[test]
    fn a_plan_that_comes_true_has_no_error() {
        // Four waypoints every 5 steps: 0.25, 0.5, 0.75, 1.0 m ahead.
        let exact: Vec<[f32; 2]> = (1..=4).map(|k| [0.25 * k as f32, 0.0]).collect();
        let errors = plan_errors(&[plan(10, vec![exact], 0)], 5, &straight(40));
        assert_eq!(errors.len(), 1);
        let e = errors[0];
        assert!(
            e.ade_m < 1e-5 && e.fde_m < 1e-5 && e.best_ade_m < 1e-5,
            "{e:?}"
        );
        assert!(e.direction_off_deg.unwrap() < 1e-3 && e.path_turn_deg == 0.0);
    }

    #[test]
    fn a_plan_to_the_side_is_scored_by_hand() {
        // The followed plan goes left at 45°, a second candidate is exact but not chosen.
        let left: Vec<[f32; 2]> = (1..=4)
            .map(|k| [0.25 * k as f32, 0.25 * k as f32])
            .collect();
        let exact: Vec<[f32; 2]> = (1..=4).map(|k| [0.25 * k as f32, 0.0]).collect();
        let errors = plan_errors(&[plan(0, vec![left, exact], 0)], 5, &straight(20));
        let e = errors[0];
        // Gaps 0.25, 0.5, 0.75, 1.0: mean 0.625, last 1.0.
        assert!((e.ade_m - 0.625).abs() < 1e-5, "{e:?}");
        assert!((e.fde_m - 1.0).abs() < 1e-5, "{e:?}");
        assert!(e.best_ade_m < 1e-5, "{e:?}");
        assert!((e.direction_off_deg.unwrap() - 45.0).abs() < 1e-3, "{e:?}");
    }

    #[test]
    fn the_plan_is_read_in_the_robot_frame_of_its_decision() {
        // The robot faces +y and drives that way: "straight ahead" in its frame is +x.
        let poses: Vec<Pose2> = (0..=20)
            .map(|k| Pose2::new(1.0, 0.05 * k as f32, std::f32::consts::FRAC_PI_2))
            .collect();
        let ahead: Vec<[f32; 2]> = (1..=4).map(|k| [0.25 * k as f32, 0.0]).collect();
        let e = plan_errors(&[plan(0, vec![ahead], 0)], 5, &poses)[0];
        assert!(e.ade_m < 1e-5, "{e:?}");
    }

    #[test]
    fn cut_short_plans_and_turns_in_place_are_left_out() {
        let ahead: Vec<[f32; 2]> = (1..=4).map(|k| [0.25 * k as f32, 0.0]).collect();
        // The horizon (step 10 + 20) runs past a 25-step path: no error.
        assert!(plan_errors(&[plan(10, vec![ahead.clone()], 0)], 5, &straight(25)).is_empty());
        // No stride, no errors.
        assert!(plan_errors(&[plan(0, vec![ahead.clone()], 0)], 0, &straight(25)).is_empty());
        // Standing still while turning: the distances count, the direction does not.
        let spin: Vec<Pose2> = (0..=20)
            .map(|k| Pose2::new(0.0, 0.0, 0.1 * k as f32))
            .collect();
        let e = plan_errors(&[plan(0, vec![ahead], 0)], 5, &spin)[0];
        assert!(
            (e.ade_m - 0.625).abs() < 1e-5 && e.direction_off_deg.is_none(),
            "{e:?}"
        );
        // It turned 1 rad by the middle waypoint's time (step 10).
        assert!((e.path_turn_deg - 1f32.to_degrees()).abs() < 1e-3, "{e:?}");
    }

    #[test]
    fn the_summary_takes_means_medians_and_the_share_off_by_30_degrees() {
        let e = |ade: f32, direction: Option<f32>| PlanError {
            step: 0,
            ade_m: ade,
            fde_m: 2.0 * ade,
            best_ade_m: 0.5 * ade,
            direction_off_deg: direction,
            path_turn_deg: 10.0 * ade,
        };
        let errors = [e(0.1, Some(10.0)), e(0.2, Some(40.0)), e(0.6, None)];
        let s = PlanSummary::of(&errors).unwrap();
        assert_eq!(s.plans, 3);
        assert!((s.ade_m_mean - 0.3).abs() < 1e-6 && (s.ade_m_median - 0.2).abs() < 1e-6);
        assert!((s.fde_m_mean - 0.6).abs() < 1e-6 && (s.best_ade_m_mean - 0.15).abs() < 1e-6);
        assert_eq!(s.direction_off_deg_median, Some(25.0));
        assert_eq!(s.direction_off_30_share, Some(0.5));
        assert!(PlanSummary::of(&[]).is_none());
        // By the path's turn (1°, 2° and 6°: two in the first bin, one in the second).
        let bins = PlanSummary::by_turn(&errors);
        assert_eq!(bins.len(), 1, "{bins:?}");
        assert_eq!((bins[0].0, bins[0].1, bins[0].2.plans), (0.0, 20.0, 3));
        let turned = [e(0.1, None), e(3.0, None), e(10.0, None)];
        let bins = PlanSummary::by_turn(&turned);
        let counts: Vec<(f32, usize)> = bins.iter().map(|b| (b.0, b.2.plans)).collect();
        assert_eq!(counts, [(0.0, 1), (20.0, 1), (90.0, 1)]);
        assert!(bins[2].1.is_infinite());
    }
}
