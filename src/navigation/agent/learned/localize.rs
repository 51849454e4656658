//! Localization on the topological graph: by the policy's distance head (the paper's,
//! [`HeadLocalization`]) or by the true position (a diagnostic, [`OracleLocalization`]).

use roamflow_topomap::{Navigator, Subgoal};
use roamflow_world::RgbdFrame;

use super::distance::{HeadDistance, PoseDistance, Query, topo};
use crate::error::{Error, Result};
use crate::navigation::agent::{Task, Truth};
use crate::navigation::graph::NavGraph;
use crate::policy::{InferencePolicy, Observation};

/// Localization by the policy's distance head (the paper's; what a robot can do).
#[derive(Clone, Copy, Debug, Default)]
pub struct HeadLocalization;

/// Localization by the true position: geodesic distance to the nodes' recording poses in
/// strides (privileged; a diagnostic row).
#[derive(Clone, Copy, Debug, Default)]
pub struct OracleLocalization;

/// How the learned agent localizes; the truth is given only to privileged variants.
pub(super) trait Localize {
    /// The name suffix in the results.
    const SUFFIX: &'static str;

    fn goal_node(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &Navigator,
        task: &Task<'_>,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize>;

    fn locate(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &mut Navigator,
        task: &Task<'_>,
        frame: &RgbdFrame,
        start: Option<usize>,
        truth: Option<&Truth<'_>>,
    ) -> Result<Subgoal>;

    /// The view of `node` that faces the way the robot comes in.
    fn way_in_view(
        &self,
        policy: &InferencePolicy<'_>,
        graph: &NavGraph,
        node: usize,
        frame: &RgbdFrame,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize>;
}

impl Localize for HeadLocalization {
    const SUFFIX: &'static str = "";

    fn goal_node(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &Navigator,
        task: &Task<'_>,
        _truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        if let Some(node) = task.graph.goal_node {
            return Ok(node);
        }
        let mut model = HeadDistance { policy };
        Ok(nav
            .localize_goal(
                &task.graph.map,
                &mut model,
                &Query::GoalImage(task.goal_rgb),
            )
            .map_err(topo)?
            .node)
    }

    fn locate(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &mut Navigator,
        task: &Task<'_>,
        frame: &RgbdFrame,
        start: Option<usize>,
        _truth: Option<&Truth<'_>>,
    ) -> Result<Subgoal> {
        let mut model = HeadDistance { policy };
        let query = Query::Frame(frame);
        match start {
            Some(goal) => nav.start(&task.graph.map, &mut model, &query, goal),
            None => nav.update(&task.graph.map, &mut model, &query),
        }
        .map_err(topo)
    }

    fn way_in_view(
        &self,
        policy: &InferencePolicy<'_>,
        graph: &NavGraph,
        node: usize,
        frame: &RgbdFrame,
        _truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        if graph.views <= 1 {
            return Ok(0);
        }
        // The view the current frame is nearest to: the node seen from the robot's side.
        let views = &graph
            .map
            .node(node)
            .ok_or_else(|| Error::config("graph", format!("no node {node}")))?
            .image
            .views;
        let goals: Vec<&[u8]> = views.iter().map(Vec::as_slice).collect();
        let d = policy.distances_to_many(&Observation::from(frame), &goals)?;
        Ok(d.iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k))
    }
}

impl Localize for OracleLocalization {
    const SUFFIX: &'static str = "_oracle_localization";

    fn goal_node(
        &self,
        _policy: &InferencePolicy<'_>,
        _nav: &Navigator,
        task: &Task<'_>,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        let truth = truth.ok_or_else(no_truth)?;
        if let Some(node) = task.graph.goal_node {
            return Ok(node);
        }
        truth
            .graph
            .nearest_node(truth.world, truth.goal.position())
            .ok_or_else(|| Error::config("graph", "no node is reachable from the goal"))
    }

    fn locate(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &mut Navigator,
        task: &Task<'_>,
        _frame: &RgbdFrame,
        start: Option<usize>,
        truth: Option<&Truth<'_>>,
    ) -> Result<Subgoal> {
        let truth = truth.ok_or_else(no_truth)?;
        let mut model = PoseDistance {
            truth,
            stride_m: policy.policy().config.actions.spacing_m,
        };
        match start {
            Some(goal) => nav.start(&task.graph.map, &mut model, &truth.pose, goal),
            None => nav.update(&task.graph.map, &mut model, &truth.pose),
        }
        .map_err(topo)
    }

    fn way_in_view(
        &self,
        _policy: &InferencePolicy<'_>,
        _graph: &NavGraph,
        node: usize,
        _frame: &RgbdFrame,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        let truth = truth.ok_or_else(no_truth)?;
        Ok(truth.graph.view_facing_from(node, truth.pose.position()))
    }
}

fn no_truth() -> Error {
    Error::config("agent", "oracle localization needs the truth")
}
