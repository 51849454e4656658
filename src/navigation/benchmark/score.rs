//! Scoring an episode from the outside: success, SPL, collisions, localizations against
//! the truth, and what the run records for relabelling and Stop replays.

use roamflow_world::wrap_angle;

use super::config::GraphKind;
use super::runner::{Benchmark, Trace};
use super::scenes::{PreparedEpisode, PreparedScene};
use crate::navigation::agent::AgentLog;
use crate::navigation::episode::{
    EpisodeResult, GoalEstimate, LocalizationRecord, plan_errors, spl,
};

impl Benchmark {
    pub(super) fn score(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        method: &str,
        trace: &Trace,
        stopped: bool,
        log: &AgentLog,
    ) -> EpisodeResult {
        let end = trace.pose;
        let success = self.config.success.is_success(stopped, end, e.goal);
        let graph = &e.graph;
        // A localization is right when it picked the node nearest the true position (along
        // the navmesh) or a node within 1 m of the robot.
        let localization_log: Vec<LocalizationRecord> = log
            .localizations
            .iter()
            .map(|&(step, node)| {
                let pose = trace.poses[step.min(trace.poses.len() - 1)];
                let correct = graph.nearest_node(&scene.world, pose.position()) == Some(node)
                    || graph
                        .poses
                        .get(node)
                        .is_some_and(|p| p.distance(&pose) <= 1.0);
                LocalizationRecord {
                    step,
                    node,
                    correct,
                    off_route_m: Some(graph.distance_to_edges(pose.position()))
                        .filter(|d| d.is_finite()),
                    heading_off_deg: Some(graph.heading_off_deg(pose)).filter(|d| d.is_finite()),
                }
            })
            .collect();
        let localizations_correct = localization_log.iter().filter(|r| r.correct).count();
        EpisodeResult {
            episode: e.index,
            scene: scene.name.clone(),
            scene_seed: scene.seed,
            method: method.to_string(),
            start: e.start,
            goal: e.goal,
            end,
            stopped,
            success,
            spl: spl(success, e.geodesic_m, trace.path_m),
            geodesic_m: e.geodesic_m,
            path_m: trace.path_m,
            final_distance_m: end.distance(&e.goal),
            closest_distance_m: trace
                .poses
                .iter()
                .map(|p| p.distance(&e.goal))
                .fold(end.distance(&e.goal), f32::min),
            reached_pose: trace
                .poses
                .iter()
                .chain([&end])
                .any(|&p| self.config.success.is_success(true, p, e.goal)),
            final_heading_error_deg: wrap_angle(end.yaw - e.goal.yaw).abs().to_degrees(),
            steps: trace.steps,
            collisions: trace.collisions,
            inference_ms: log.inference_ms.clone(),
            localizations: log.localizations.len(),
            localizations_correct,
            localization_log,
            graph_nodes: graph.poses.len(),
            visited: match self.config.visit_every {
                0 => Vec::new(),
                n => trace.poses.iter().step_by(n).copied().collect(),
            },
            route: match (self.config.visit_every, self.config.graph) {
                (1.., GraphKind::Route) => graph.poses.clone(),
                _ => Vec::new(),
            },
            look_arounds: log.look_arounds,
            heading_turn_steps: log.heading_turn_steps,
            goal_estimates: log
                .goal_estimates
                .iter()
                .map(|&(step, strides)| {
                    let pose = trace.poses[step.min(trace.poses.len() - 1)];
                    GoalEstimate {
                        step,
                        strides,
                        distance_m: pose.distance(&e.goal),
                        heading_error_deg: wrap_angle(pose.yaw - e.goal.yaw).abs().to_degrees(),
                    }
                })
                .collect(),
            plan_errors: plan_errors(&log.plans, log.plan_stride, &trace.poses),
        }
    }
}
