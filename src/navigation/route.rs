//! Route graphs: the topological map as NoMaD and ViNT deploy it.
//!
//! For each episode the Hybrid A* expert drives the route from the start to the goal once
//! (its plan keeps a clearance margin, unlike the navmesh's shortest path, which touches
//! the inflated obstacles); the frames of that drive become a chain of nodes, one every
//! [`RouteConfig::node_spacing_m`] metres of driving or [`RouteConfig::node_turn_deg`] of
//! turning, whichever comes first. The last node is the goal view at the goal pose
//! (heading included), and that frame is the goal image handed to every agent, as the
//! paper's data takes the RGB image at the terminal step of a trajectory as its goal.
//!
//! One node per metre, rather than NoMaD's one per second: the policy's distance head
//! counts in strides of 0.25 m, so nodes 4 strides apart sit beyond the close threshold
//! of 3 and stay separable, and the training goals are drawn at that spacing; our expert
//! also slows and turns in place, so a time-based chain would crowd the corners. The
//! turn rule puts a node inside in-place turns, where the view changes with no distance
//! travelled (NoMaD's time-based chain gets those for free).

use roamflow_world::{Camera, ExpertConfig, HybridAStar, Pose2, World, wrap_angle};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use super::graph::{NavGraph, NodeViews, RecordedGraph};
use crate::error::{Error, Result};
use roamflow_topomap::TopoMap;

/// How an episode's route graph is recorded and where the agent starts on it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RouteConfig {
    /// Metres of driving between consecutive nodes. Default 1.0.
    pub node_spacing_m: f32,
    /// Also place a node once the heading has turned this many degrees since the last one
    /// (so that chords between nodes stay within a few cm of the expert's arcs, inside its
    /// 5 cm clearance margin). Default 20.
    pub node_turn_deg: f32,
    /// The agent starts this far (at most, metres) from the recorded start, in a random
    /// direction, so that it does not see the recorded frames pixel for pixel. Default 0.2.
    pub start_offset_m: f32,
    /// ...and with its heading turned by at most this many degrees. Default 10.
    pub start_offset_deg: f32,
    /// The expert that drives the route.
    pub expert: ExpertConfig,
}

impl Default for RouteConfig {
    fn default() -> Self {
        Self {
            node_spacing_m: 1.0,
            node_turn_deg: 20.0,
            start_offset_m: 0.2,
            start_offset_deg: 10.0,
            expert: ExpertConfig::default(),
        }
    }
}

impl RouteConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.node_spacing_m > 0.0 && self.node_turn_deg > 0.0) {
            return Err(Error::config(
                "route.node_spacing_m / node_turn_deg",
                "must be positive",
            ));
        }
        if !(self.start_offset_m >= 0.0 && self.start_offset_deg >= 0.0) {
            return Err(Error::config(
                "route.start_offset_m / start_offset_deg",
                "must be >= 0",
            ));
        }
        Ok(())
    }
}

/// The poses of a drive at which nodes are placed: the first, then one each
/// `spacing` metres travelled or `turn` radians turned since the last node. A node due
/// within [`IN_PLACE_M`] of the last one (inside an in-place turn) replaces it
/// instead, so that a turn leaves one node facing the way the drive goes on, not a cluster
/// that would fill the localization window; the first node always stays. `goal` comes last
/// (replacing a chain node closer to it than half a spacing with less than half a turn
/// between them).
pub fn route_node_poses(drive: &[Pose2], goal: Pose2, spacing: f32, turn: f32) -> Vec<Pose2> {
    let mut nodes: Vec<Pose2> = route_node_frames(drive, spacing, turn)
        .into_iter()
        .map(|k| drive[k])
        .collect();
    if nodes.len() > 1 && goal_replaces(nodes[nodes.len() - 1], goal, spacing, turn) {
        nodes.pop();
    }
    nodes.push(goal);
    nodes
}

/// The frames of a recorded drive that become route nodes when its last frame is the goal
/// view: the chain of [`route_node_frames`], then the last frame (replacing a chain node
/// right next to it, as [`route_node_poses`] does with its goal).
pub fn route_graph_frames(drive: &[Pose2], spacing: f32, turn: f32) -> Vec<usize> {
    let Some(last) = drive.len().checked_sub(1) else {
        return Vec::new();
    };
    let mut nodes = route_node_frames(drive, spacing, turn);
    if nodes.len() > 1 && goal_replaces(drive[nodes[nodes.len() - 1]], drive[last], spacing, turn) {
        nodes.pop();
    }
    if nodes.last() != Some(&last) {
        nodes.push(last);
    }
    nodes
}

/// Whether the goal node replaces the chain's last node `last`: closer than half a
/// spacing, with less than half a turn between them.
pub fn goal_replaces(last: Pose2, goal: Pose2, spacing: f32, turn: f32) -> bool {
    last.distance(&goal) < 0.5 * spacing && wrap_angle(last.yaw - goal.yaw).abs() < 0.5 * turn
}

/// The indices into `drive` of the chain nodes of [`route_node_poses`] (without the goal
/// node): the placement rule alone, for any recorded drive (the offline localization
/// metric places nodes on held-out demonstrations with it).
pub fn route_node_frames(drive: &[Pose2], spacing: f32, turn: f32) -> Vec<usize> {
    let mut nodes: Vec<usize> = Vec::new();
    let mut travelled = 0.0;
    for (k, &pose) in drive.iter().enumerate() {
        if k > 0 {
            travelled += pose.distance(&drive[k - 1]);
        }
        let due = match nodes.last() {
            None => true,
            Some(&last) => {
                travelled >= spacing || wrap_angle(pose.yaw - drive[last].yaw).abs() >= turn
            }
        };
        if !due {
            continue;
        }
        let n = nodes.len();
        if n > 1 && pose.distance(&drive[nodes[n - 1]]) < IN_PLACE_M {
            nodes[n - 1] = k;
        } else {
            nodes.push(k);
        }
        travelled = 0.0;
    }
    nodes
}

/// Nodes closer than this (metres) count as one place: the later replaces the earlier.
pub const IN_PLACE_M: f32 = 0.05;

/// Records the route graph of one episode: the expert drives from `start` to `goal`, and
/// its frames (rendered by `camera`, the policy's) become a chain whose last node is the
/// goal view. An episode the expert cannot plan is an error.
pub fn build_route_graph(
    world: &World,
    camera: &Camera,
    start: Pose2,
    goal: Pose2,
    config: &RouteConfig,
) -> Result<RecordedGraph> {
    config.validate()?;
    let plan = HybridAStar::new(config.expert.clone())?.plan(world, start, goal)?;
    let poses = route_node_poses(
        &plan.poses,
        goal,
        config.node_spacing_m,
        config.node_turn_deg.to_radians(),
    );
    let mut map: TopoMap<NodeViews> = TopoMap::new();
    let mut edge_view = BTreeMap::new();
    for (id, &pose) in poses.iter().enumerate() {
        let frame = camera.render(pose)?;
        map.add_node(
            NodeViews {
                node: id,
                views: vec![frame.rgb().to_vec()],
                localization_views: vec![0],
                localization_depths: vec![frame.depth().to_vec()],
            },
            None,
        );
        if id > 0 {
            map.add_edge(id - 1, id, 1.0)
                .map_err(|e| Error::config("route graph", e.to_string()))?;
            edge_view.insert((id - 1, id), 0);
            edge_view.insert((id, id - 1), 0);
        }
    }
    let goal_node = poses.len() - 1;
    RecordedGraph::new(
        NavGraph {
            map,
            edge_view,
            views: 1,
            goal_node: Some(goal_node),
        },
        poses,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nodes_every_metre_and_at_turns_with_the_goal_last() {
        // 3.05 m straight at 5 cm a step, then a quarter turn in place in 0.1 rad steps.
        let mut drive: Vec<Pose2> = (0..=61)
            .map(|k| Pose2::new(0.05 * k as f32, 0.0, 0.0))
            .collect();
        for k in 1..=16 {
            drive.push(Pose2::new(3.05, 0.0, 0.1 * k as f32));
        }
        let goal = Pose2::new(3.05, 0.0, 1.6);
        let nodes = route_node_poses(&drive, goal, 1.0, 45f32.to_radians());
        let xs: Vec<f32> = nodes.iter().map(|p| p.x).collect();
        // Start, 1, 2 m, then the goal: the nodes of the in-place turn at the end replace
        // the 3 m node (5 cm before it, one place), and the last of them is the goal pose.
        assert_eq!(nodes.len(), 4, "{nodes:?}");
        for (x, want) in xs.iter().zip([0.0, 1.0, 2.0, 3.05]) {
            // Within one 5 cm step (the metres are summed in floating point).
            assert!((x - want).abs() < 0.051, "{xs:?}");
        }
        assert_eq!(*nodes.last().unwrap(), goal);
        // An in-place turn at the start leaves the start and one node after the turn.
        let mut spin: Vec<Pose2> = (0..=16)
            .map(|k| Pose2::new(0.0, 0.0, 0.1 * k as f32))
            .collect();
        spin.extend((1..=10).map(|k| Pose2::new(0.0, 0.05 * k as f32, 1.6)));
        let nodes = route_node_poses(&spin, Pose2::new(0.0, 3.0, 1.6), 1.0, 20f32.to_radians());
        assert_eq!(nodes.len(), 3, "{nodes:?}");
        assert_eq!(nodes[0], spin[0]);
        assert!(
            nodes[1].position().length() < 1e-6 && nodes[1].yaw >= 1.4,
            "{:?}",
            nodes[1]
        );
        // A chain node on top of the goal is replaced by it.
        let straight: Vec<Pose2> = (0..=40)
            .map(|k| Pose2::new(0.05 * k as f32, 0.0, 0.0))
            .collect();
        let goal = Pose2::new(2.0, 0.0, 0.0);
        let nodes = route_node_poses(&straight, goal, 1.0, 1.0);
        assert_eq!(nodes.len(), 3, "{nodes:?}");
        assert_eq!(nodes[2], goal);
    }

    #[test]
    fn node_frames_are_the_chain_of_node_poses() {
        // A drive with a stop-and-turn in the middle: the frames are increasing indices,
        // the first frame first, and they are exactly the chain nodes (the goal aside).
        let mut drive: Vec<Pose2> = (0..40)
            .map(|k| Pose2::new(0.05 * k as f32, 0.0, 0.0))
            .collect();
        drive.extend((1..=20).map(|k| Pose2::new(1.95, 0.0, 0.08 * k as f32)));
        drive.extend((1..40).map(|k| Pose2::new(1.95, 0.05 * k as f32, 1.6)));
        let frames = route_node_frames(&drive, 1.0, 20f32.to_radians());
        assert_eq!(frames[0], 0);
        assert!(frames.windows(2).all(|w| w[0] < w[1]), "{frames:?}");
        let far_goal = Pose2::new(1.95, 9.0, 1.6);
        let poses = route_node_poses(&drive, far_goal, 1.0, 20f32.to_radians());
        let chain: Vec<Pose2> = frames.iter().map(|&k| drive[k]).collect();
        assert_eq!(&poses[..poses.len() - 1], chain.as_slice());
        // By hand: the start, 1 m on (frame 20), one node for the whole in-place turn
        // (the last of its frames, facing on), then 1 m up the new way (frame 79).
        assert_eq!(frames, [0, 20, 59, 79]);
    }
}
