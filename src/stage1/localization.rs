//! Offline localization on route graphs: how well the distance head would localize the
//! robot along held-out demonstrations, before any closed loop.
//!
//! Each held-out trajectory becomes a route graph as the benchmark records one
//! ([`route_graph_frames`]: a node every metre of driving or 20° of turn, then the goal
//! node at the last frame), and every
//! waypoint stride between the nodes becomes a query: the frame seen there against the
//! node images in the localization window (NoMaD's: the nodes at most `radius` hops from
//! the node nearest the truth, as if the previous localization was right). The query is
//! localized right when the node with the smallest predicted distance is the one nearest
//! the robot along the navmesh, or a node within 1 m of it: the benchmark's rule
//! ([`crate::navigation::Benchmark`]). Frames recorded at a node are left out (there the
//! answer is the node's own image). A second figure lets the window follow the previous
//! pick instead, as the agent's navigator does, so that one wrong pick can carry over.
//!
//! This is easier than closed loop (the queries lie on the recorded route, not where the
//! agent drifted to) and it runs in seconds, so training can track it.

use std::collections::BTreeMap;

use roamflow_topomap::NavigatorConfig;
use serde::{Deserialize, Serialize};

use super::samples::SceneGeodesic;
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::navigation::{RouteConfig, route_graph_frames};
use crate::policy::{Observation, RoamFlowPolicy};

/// How route graphs are laid on held-out trajectories.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LocalizationConfig {
    /// Metres of driving between nodes (the benchmark's route graphs: 1).
    pub node_spacing_m: f32,
    /// Also a node after this many degrees of turn (the benchmark's: 20).
    pub node_turn_deg: f32,
    /// Localization window in hops each way (NoMaD's and the agent's: 4).
    pub radius: usize,
    /// A query every this many frames (the action space's waypoint stride: 5).
    pub query_every: usize,
    /// A node this close to the robot also counts as right, metres (the benchmark's: 1).
    pub near_m: f32,
}

impl Default for LocalizationConfig {
    fn default() -> Self {
        let route = RouteConfig::default();
        Self {
            node_spacing_m: route.node_spacing_m,
            node_turn_deg: route.node_turn_deg,
            radius: NavigatorConfig::default().radius,
            query_every: 5,
            near_m: 1.0,
        }
    }
}

/// What the offline localization found.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LocalizationMetrics {
    /// Queries localized.
    pub queries: usize,
    /// Share localized right, the window centred on the truth (NaN without queries).
    pub accuracy: f64,
    /// Share whose pick is the nearest node itself (no 1 m allowance).
    pub exact_accuracy: f64,
    /// Share localized right when the window follows the previous pick along the
    /// trajectory, as the agent's does (from the first node on): errors carry over.
    pub tracked_accuracy: f64,
    /// Mean number of nodes between the pick and the nearest node.
    pub mean_node_error: f64,
    /// Accuracy and queries per scene family (`apartment`, `office`, or `unknown`).
    pub by_family: BTreeMap<String, (f64, usize)>,
}

/// Localizes every query of `dataset`'s trajectories with `policy`'s distance head (see
/// the module docs). `geodesic` answers for `dataset`'s scenes.
pub fn route_localization(
    policy: &RoamFlowPolicy,
    dataset: &Dataset,
    geodesic: &(impl SceneGeodesic + ?Sized),
    config: &LocalizationConfig,
) -> Result<LocalizationMetrics> {
    if config.query_every == 0 || !(config.node_spacing_m > 0.0 && config.node_turn_deg > 0.0) {
        return Err(Error::config(
            "localization",
            "query_every, node_spacing_m and node_turn_deg must be positive",
        ));
    }
    let (mut queries, mut node_error) = (0usize, 0usize);
    let (mut correct, mut exact, mut tracked) = (0usize, 0usize, 0usize);
    let mut by_family: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for traj in &dataset.trajectories {
        // The chain, then the goal node at the last frame, as the benchmark records it.
        let nodes = route_graph_frames(
            &traj.poses,
            config.node_spacing_m,
            config.node_turn_deg.to_radians(),
        );
        if nodes.len() < 2 {
            continue;
        }
        let family = dataset
            .scenes
            .get(traj.scene)
            .and_then(|s| s.scene.family.clone())
            .unwrap_or_else(|| "unknown".into());
        let images: Vec<&[u8]> = nodes
            .iter()
            .map(|&k| traj.frames[k].rgb.as_slice())
            .collect();
        let window = |centre: usize| {
            centre.saturating_sub(config.radius)..=(centre + config.radius).min(nodes.len() - 1)
        };
        // The agent starts localized at the first node.
        let mut last_pick = 0usize;
        for q in (0..traj.poses.len()).step_by(config.query_every) {
            if nodes.contains(&q) {
                continue;
            }
            let at = traj.poses[q];
            // The truth, as the benchmark takes it: the node nearest along the navmesh
            // (nodes it cannot reach do not count); the straight line only where the
            // navmesh reaches none.
            let line: Vec<f32> = nodes
                .iter()
                .map(|&k| at.position().distance(traj.poses[k].position()))
                .collect();
            let reach: Vec<f32> = nodes
                .iter()
                .map(|&k| {
                    geodesic
                        .geodesic(traj.scene, at.position(), traj.poses[k].position())
                        .unwrap_or(f32::INFINITY)
                })
                .collect();
            let truth = argmin(&reach)
                .or_else(|| argmin(&line))
                .expect("two nodes or more");
            let frame = &traj.frames[q];
            let depth = frame.depth_m();
            let observation = Observation {
                rgb: &frame.rgb,
                depth: &depth,
            };
            let mut predicted = Vec::with_capacity(nodes.len());
            for chunk in images.chunks(64) {
                predicted.extend(policy.distances_to_many(&observation, chunk)?);
            }
            let pick_in = |range: std::ops::RangeInclusive<usize>| -> Result<usize> {
                let start = *range.start();
                argmin(&predicted[range])
                    .map(|k| start + k)
                    .ok_or_else(|| Error::Input {
                        what: "distance head",
                        reason: "no finite distance in the localization window".into(),
                    })
            };
            let right = |pick: usize| {
                pick == truth || at.distance(&traj.poses[nodes[pick]]) <= config.near_m
            };
            let pick = pick_in(window(truth))?;
            last_pick = pick_in(window(last_pick))?;
            queries += 1;
            correct += usize::from(right(pick));
            exact += usize::from(pick == truth);
            tracked += usize::from(right(last_pick));
            node_error += pick.abs_diff(truth);
            let f = by_family.entry(family.clone()).or_default();
            f.0 += usize::from(right(pick));
            f.1 += 1;
        }
    }
    let share = |a: usize, n: usize| {
        if n == 0 {
            f64::NAN
        } else {
            a as f64 / n as f64
        }
    };
    Ok(LocalizationMetrics {
        queries,
        accuracy: share(correct, queries),
        exact_accuracy: share(exact, queries),
        tracked_accuracy: share(tracked, queries),
        mean_node_error: share(node_error, queries),
        by_family: by_family
            .into_iter()
            .map(|(k, (c, n))| (k, (share(c, n), n)))
            .collect(),
    })
}

/// Index of the smallest finite value.
fn argmin(values: &[f32]) -> Option<usize> {
    values
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, _)| k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmin_skips_non_finite_values() {
        assert_eq!(argmin(&[3.0, f32::NAN, 1.0, 2.0]), Some(2));
        assert_eq!(argmin(&[f32::NAN, f32::INFINITY]), None);
        assert_eq!(argmin(&[]), None);
    }
}
