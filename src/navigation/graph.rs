//! The robot's topological graph ([`NavGraph`], images and edges, no poses), the same with
//! its recording poses ([`RecordedGraph`], for scoring and the privileged references), and
//! the coverage graph of a whole scene ([`build_graph`]; the route graph of one episode is
//! in [`route`](super::route)).
//!
//! ## Coverage graphs
//!
//! A traversal is a tour through random navmesh points along shortest paths, as a person
//! recording the graph would walk; a node is placed every [`GraphConfig::node_spacing_m`]
//! metres. After the random tours, coverage tours start at a recorded node and visit the
//! places still farther than [`GraphConfig::coverage_m`] from every node (in line of
//! sight), until none is left, so that no room is missing from the graph. Traversals are joined where they pass the same place (within
//! [`GraphConfig::connect_radius_m`] with a free line of sight), so the graph covers the
//! scene and localization is a real problem, not a walk along the episode's own route.
//!
//! Each node stores [`GraphConfig::views`] RGB views at evenly spaced headings. The edges
//! are undirected, but an image faces one way: for the edge `a → b` the subgoal image is
//! the view of `b` closest to the direction from `a` to `b` (fixed when the graph is
//! built, from the recording's poses, as a recorded route would be). Localization compares
//! the observation with the views along the recording (at most two per node).

use std::collections::BTreeMap;

use rand::Rng;
use roamflow_topomap::TopoMap;
use roamflow_world::{Camera, Pose2, Vec2, World, wrap_angle};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How the graph of a scene is recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GraphConfig {
    /// Number of tours through random places (before the coverage tours). Default 3.
    pub traversals: usize,
    /// Destinations per tour (random ones, or open places on a coverage tour). Default 6.
    pub stops_per_traversal: usize,
    /// Metres between consecutive nodes. Default 1.0.
    pub node_spacing_m: f32,
    /// Nodes of different tours closer than this, with a free line of sight, are joined.
    /// Default 1.2 m.
    pub connect_radius_m: f32,
    /// Views per node at evenly spaced headings. Default 8.
    pub views: usize,
    /// Every free place should have a node within this distance in line of sight;
    /// coverage tours go to the places that do not. Default 1.5 m.
    pub coverage_m: f32,
    /// At most this many coverage tours after the random ones. Default 8.
    pub max_coverage_tours: usize,
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            traversals: 3,
            stops_per_traversal: 6,
            node_spacing_m: 1.0,
            connect_radius_m: 1.2,
            views: 8,
            coverage_m: 1.5,
            max_coverage_tours: 8,
        }
    }
}

impl GraphConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.traversals == 0 || self.stops_per_traversal == 0 || self.views == 0 {
            return Err(Error::config(
                "coverage",
                "traversals, stops_per_traversal and views must be >= 1",
            ));
        }
        if !(self.node_spacing_m > 0.0 && self.connect_radius_m >= 0.0) {
            return Err(Error::config(
                "coverage.node_spacing_m / connect_radius_m",
                "must be positive / >= 0",
            ));
        }
        Ok(())
    }
}

/// The images of a node: what the robot recorded there.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeViews {
    /// The node's id in its graph.
    pub node: usize,
    /// RGB images (HWC). On a coverage graph view `k` faces heading `2πk / views` (world
    /// frame); a route graph's node has one view, the frame recorded there.
    pub views: Vec<Vec<u8>>,
    /// The views localization compares against (those the recording's own edges use).
    pub localization_views: Vec<usize>,
    /// The depth images (metres) of the localization views, in the same order (goal
    /// localization compares each such view, as an observation, with the goal image; no
    /// other view's depth is used, so none is kept).
    pub localization_depths: Vec<Vec<f32>>,
}

/// A scene's topological graph as the robot has it: nodes with their images, edges, and
/// for every directed edge the image to head for. It holds no pose: the poses the graph
/// was recorded at stay in [`RecordedGraph`], which only the benchmark and the privileged
/// reference agents see.
#[derive(Clone, Debug)]
pub struct NavGraph {
    /// The graph; node payloads are the views, and the nodes carry no pose.
    pub map: TopoMap<NodeViews>,
    /// For each directed edge `(a, b)`, the view of `b` facing the way from `a` to `b`.
    pub edge_view: BTreeMap<(usize, usize), usize>,
    /// Views per node (1 on a route graph).
    pub views: usize,
    /// The node the goal image was recorded at, when the graph says so (a route graph's
    /// last node, as NoMaD's deployment names its goal node); `None` on a coverage graph,
    /// where the agent localizes the goal image itself.
    pub goal_node: Option<usize>,
}

impl NavGraph {
    /// The view of `path[i]` to use as the subgoal image when the agent heads along `path`
    /// (a path of the graph, e.g. [`roamflow_topomap::Subgoal::path`]): the view facing
    /// the way from `path[i - 1]`. For `i == 0` the way in is the robot's own, which only
    /// the caller knows: `from_robot` names that view. An `i` past the path, or two
    /// consecutive path nodes without an edge, is an error (it used to fall back to view 0,
    /// an image facing an arbitrary way).
    pub fn subgoal_view(&self, path: &[usize], i: usize, from_robot: usize) -> Result<usize> {
        let node = *path.get(i).ok_or_else(|| {
            Error::config(
                "graph",
                format!("subgoal index {i} past a path of {}", path.len()),
            )
        })?;
        let k = match i {
            0 => from_robot,
            _ => *self.edge_view.get(&(path[i - 1], node)).ok_or_else(|| {
                Error::config(
                    "graph",
                    format!("no edge {} -> {node} on the path", path[i - 1]),
                )
            })?,
        };
        if k >= self.views {
            return Err(Error::config(
                "graph",
                format!("view {k} of a graph with {} views per node", self.views),
            ));
        }
        Ok(k)
    }

    /// The RGB image of view `k` of `node`.
    pub fn image(&self, node: usize, k: usize) -> Result<&[u8]> {
        self.map
            .node(node)
            .and_then(|n| n.image.views.get(k))
            .map(Vec::as_slice)
            .ok_or_else(|| Error::config("graph", format!("no view {k} of node {node}")))
    }

    /// The heading of view `k` (world frame; coverage graphs).
    pub fn view_yaw(&self, k: usize) -> f32 {
        view_yaw(k, self.views)
    }
}

/// A graph with the poses it was recorded at: what the benchmark scores localization
/// against and what the privileged reference agents steer by. The learned agent is handed
/// [`RecordedGraph::graph`] alone.
#[derive(Clone, Debug)]
pub struct RecordedGraph {
    /// The robot's graph.
    pub graph: NavGraph,
    /// The recording pose of every node, by id (the heading is the recording's direction
    /// of travel).
    pub poses: Vec<Pose2>,
}

impl RecordedGraph {
    /// Joins a graph and its nodes' poses (one per node).
    pub fn new(graph: NavGraph, poses: Vec<Pose2>) -> Result<Self> {
        if poses.len() != graph.map.len() {
            return Err(Error::config(
                "graph",
                format!("{} poses for {} nodes", poses.len(), graph.map.len()),
            ));
        }
        Ok(Self { graph, poses })
    }

    /// The node whose recorded position is nearest to `p` along the navmesh (geodesic
    /// distance, so that a node behind a wall does not count as near; evaluation and
    /// privileged agents only).
    pub fn nearest_node(&self, world: &World, p: Vec2) -> Option<usize> {
        // Geodesic >= straight-line distance: visit nodes by straight-line distance and stop
        // once it exceeds the best geodesic found (navmesh queries are the cost).
        let mut by_line: Vec<(usize, f32, Vec2)> = self
            .poses
            .iter()
            .enumerate()
            .map(|(id, q)| (id, p.distance(q.position()), q.position()))
            .collect();
        by_line.sort_by(|a, b| a.1.total_cmp(&b.1));
        let mut best: Option<(usize, f32)> = None;
        for (id, line, q) in by_line {
            if best.is_some_and(|(_, g)| line > g) {
                break;
            }
            if let Some(g) = world.geodesic_distance(p, q)
                && best.is_none_or(|(_, b)| g < b)
            {
                best = Some((id, g));
            }
        }
        best.map(|(id, _)| id)
    }

    /// Straight-line distance from `p` to the nearest edge of the graph, each edge the
    /// segment between its nodes' recorded positions (to the nearest node where the graph
    /// has no edge; NaN for a graph without nodes). On a route graph this is how far the
    /// robot has left the recorded route.
    pub fn distance_to_edges(&self, p: Vec2) -> f32 {
        let by_edges = self
            .graph
            .map
            .edges()
            .filter_map(|e| {
                Some(segment_distance(
                    p,
                    self.poses.get(e.a)?.position(),
                    self.poses.get(e.b)?.position(),
                ))
            })
            .fold(f32::INFINITY, f32::min);
        let by_nodes = self
            .poses
            .iter()
            .map(|q| p.distance(q.position()))
            .fold(f32::INFINITY, f32::min);
        match by_edges.min(by_nodes) {
            d if d.is_finite() => d,
            _ => f32::NAN,
        }
    }

    /// Absolute heading difference, degrees, between `pose` and the recorded heading of the
    /// node nearest it in a straight line (NaN for a graph without nodes).
    pub fn heading_off_deg(&self, pose: Pose2) -> f32 {
        self.poses
            .iter()
            .min_by(|a, b| {
                a.position()
                    .distance(pose.position())
                    .total_cmp(&b.position().distance(pose.position()))
            })
            .map_or(f32::NAN, |q| {
                wrap_angle(pose.yaw - q.yaw).abs().to_degrees()
            })
    }

    /// The view of `node` facing most nearly from `from` towards it (the node's recording
    /// heading when the two coincide): the way-in view of a robot standing at `from`.
    pub fn view_facing_from(&self, node: usize, from: Vec2) -> usize {
        let Some(q) = self.poses.get(node) else {
            return 0;
        };
        let d = q.position() - from;
        let yaw = if d.length() > 1e-3 {
            d.y.atan2(d.x)
        } else {
            q.yaw
        };
        nearest_view(yaw, self.graph.views)
    }
}

/// The view of `views` whose heading is nearest to `yaw`.
pub(crate) fn nearest_view(yaw: f32, views: usize) -> usize {
    (0..views)
        .min_by(|&a, &b| {
            wrap_angle(view_yaw(a, views) - yaw)
                .abs()
                .total_cmp(&wrap_angle(view_yaw(b, views) - yaw).abs())
        })
        .unwrap_or(0)
}

/// The heading (world frame) of view `k` of `views`.
/// Straight-line distance from `p` to the segment `a`–`b` (to `a` when they coincide).
pub(crate) fn segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f32 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let s = if len2 > 0.0 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + ab * s)
}

fn view_yaw(k: usize, views: usize) -> f32 {
    std::f32::consts::TAU * k as f32 / views as f32
}

/// Nodes along a polyline: every vertex (so that the chord between consecutive nodes
/// stays on the path, which the navmesh keeps clear of the robot) and extra points so that
/// no two consecutive nodes are more than `spacing` apart. Each comes with the heading of
/// its segment.
fn resample(points: &[Vec2], spacing: f32) -> Vec<(Vec2, f32)> {
    let mut out: Vec<(Vec2, f32)> = Vec::new();
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = a.distance(b);
        if len < 1e-3 {
            continue;
        }
        let yaw = (b.y - a.y).atan2(b.x - a.x);
        // A vertex closer than a fifth of the spacing to the previous node adds nothing.
        if out
            .last()
            .is_none_or(|(p, _)| p.distance(a) > 0.2 * spacing)
        {
            out.push((a, yaw));
        }
        let pieces = (len / spacing).ceil() as usize;
        for k in 1..pieces {
            out.push((a + (b - a) * (k as f32 / pieces as f32), yaw));
        }
    }
    if let (Some(&last), Some(&(_, yaw))) = (points.last(), out.last()) {
        out.push((last, yaw));
    }
    out
}

/// Places probed for coverage.
const COVERAGE_PROBES: usize = 400;

/// Records the graph of `world` with `camera` (whose image size is the policy's).
pub fn build_graph(
    world: &World,
    camera: &Camera,
    config: &GraphConfig,
    rng: &mut impl Rng,
) -> Result<RecordedGraph> {
    config.validate()?;
    let navmesh = world.navmesh();
    // All tours stay on the largest-area piece the first point falls in.
    let anchor = navmesh
        .sample_point(rng)
        .ok_or_else(|| Error::config("graph", "the scene has no free space"))?;
    let piece = navmesh.piece_of(anchor);
    // Nodes (position, recording heading, traversal) first, then the edges, then the
    // views each directed edge uses; the map is assembled at the end.
    let mut poses: Vec<Pose2> = Vec::new();
    let mut traversal_of: Vec<usize> = Vec::new();
    let mut edges: Vec<(usize, usize, f32)> = Vec::new();
    let collision = world.collision();
    let mut record =
        |route: &[Vec2], t: usize, poses: &mut Vec<Pose2>, traversal_of: &mut Vec<usize>| {
            let first = poses.len();
            for (p, yaw) in resample(route, config.node_spacing_m) {
                if poses.len() > first {
                    edges.push((poses.len() - 1, poses.len(), 1.0));
                }
                poses.push(Pose2::new(p.x, p.y, yaw));
                traversal_of.push(t);
            }
        };
    let tour = |stops: &[Vec2]| {
        let mut route: Vec<Vec2> = Vec::new();
        for w in stops.windows(2) {
            if let Some(path) = world.shortest_path(w[0], w[1]) {
                route.extend(path.into_iter().skip(usize::from(!route.is_empty())));
            }
        }
        route
    };
    for t in 0..config.traversals {
        let mut stops = Vec::new();
        let mut tries = 0;
        while stops.len() < config.stops_per_traversal + 1 && tries < 200 {
            tries += 1;
            if let Some(p) = navmesh.sample_point(rng)
                && navmesh.piece_of(p) == piece
            {
                stops.push(p);
            }
        }
        record(&tour(&stops), t, &mut poses, &mut traversal_of);
    }
    // Coverage: probe places of the piece; a probe is covered by a node near it in sight.
    let probes: Vec<Vec2> = (0..COVERAGE_PROBES)
        .filter_map(|_| navmesh.sample_point(rng))
        .filter(|&p| navmesh.piece_of(p) == piece)
        .collect();
    let covered = |p: Vec2, poses: &[Pose2]| {
        poses.iter().any(|q| {
            let q = q.position();
            p.distance(q) <= config.coverage_m && collision.segment_is_free(p, q, 0.0)
        })
    };
    for t in config.traversals..config.traversals + config.max_coverage_tours {
        let mut open: Vec<Vec2> = probes
            .iter()
            .copied()
            .filter(|&p| !covered(p, &poses))
            .collect();
        let Some(&target) = open.first() else {
            break;
        };
        // Start on the graph (at the node nearest the first open place), then visit the
        // open places nearest-first.
        let start = poses
            .iter()
            .map(|q| q.position())
            .min_by(|a, b| a.distance(target).total_cmp(&b.distance(target)))
            .unwrap_or(target);
        let mut stops = vec![start];
        while stops.len() < config.stops_per_traversal + 1 && !open.is_empty() {
            let here = *stops.last().expect("not empty");
            let (k, _) = open
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.distance(here).total_cmp(&b.1.distance(here)))
                .expect("not empty");
            let next = open.swap_remove(k);
            open.retain(|&p| p.distance(next) > config.coverage_m);
            stops.push(next);
        }
        record(&tour(&stops), t, &mut poses, &mut traversal_of);
    }
    if poses.is_empty() {
        return Err(Error::config("graph", "no traversal could be recorded"));
    }
    let robot_radius = world.robot().radius;
    let before = edges.len();
    for a in 0..poses.len() {
        for b in a + 1..poses.len() {
            if traversal_of[a] == traversal_of[b] {
                continue;
            }
            let (pa, pb) = (poses[a].position(), poses[b].position());
            let d = pa.distance(pb);
            if d <= config.connect_radius_m && collision.segment_is_free(pa, pb, robot_radius) {
                edges.push((a, b, d.max(0.05) / config.node_spacing_m));
            }
        }
    }
    let proximity_edges = edges.len() - before;
    let views = config.views;
    let view_towards = |yaw: f32| nearest_view(yaw, views);
    let mut edge_view = BTreeMap::new();
    let mut used: Vec<Vec<usize>> = vec![Vec::new(); poses.len()];
    let chain_edges = edges.len() - proximity_edges;
    for (i, &(a, b, _)) in edges.iter().enumerate() {
        for (from, to) in [(a, b), (b, a)] {
            let (p, q) = (poses[from].position(), poses[to].position());
            let yaw = if p.distance(q) > 1e-3 {
                (q.y - p.y).atan2(q.x - p.x)
            } else {
                poses[to].yaw
            };
            let k = view_towards(yaw);
            edge_view.insert((from, to), k);
            // Localization compares with the views along the recorded traversal (forward
            // and backward): at most two per node, which keeps it affordable.
            if i < chain_edges && !used[to].contains(&k) {
                used[to].push(k);
            }
        }
    }
    let mut map: TopoMap<NodeViews> = TopoMap::new();
    for (id, (pose, mut localization_views)) in poses.iter().zip(used).enumerate() {
        if localization_views.is_empty() {
            localization_views.push(view_towards(pose.yaw));
        }
        localization_views.sort_unstable();
        let frames = (0..views)
            .map(|k| Ok(camera.render(Pose2::new(pose.x, pose.y, view_yaw(k, views)))?))
            .collect::<Result<Vec<_>>>()?;
        map.add_node(
            NodeViews {
                node: id,
                views: frames.iter().map(|f| f.rgb().to_vec()).collect(),
                localization_depths: localization_views
                    .iter()
                    .map(|&k| frames[k].depth().to_vec())
                    .collect(),
                localization_views,
            },
            None,
        );
    }
    for (a, b, cost) in edges {
        map.add_edge(a, b, cost)
            .map_err(|e| Error::config("graph", e.to_string()))?;
    }
    RecordedGraph::new(
        NavGraph {
            map,
            edge_view,
            views,
            goal_node: None,
        },
        poses,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three nodes at (0,0), (2,0), (2,2) heading along the x axis, the first two joined.
    fn l_shaped() -> RecordedGraph {
        let poses = vec![
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(2.0, 0.0, 0.0),
            Pose2::new(2.0, 2.0, 0.0),
        ];
        let mut map: TopoMap<NodeViews> = TopoMap::new();
        for node in 0..poses.len() {
            map.add_node(
                NodeViews {
                    node,
                    views: vec![Vec::new()],
                    localization_views: vec![0],
                    localization_depths: vec![Vec::new()],
                },
                None,
            );
        }
        map.add_edge(0, 1, 1.0).unwrap();
        let graph = NavGraph {
            map,
            edge_view: BTreeMap::new(),
            views: 1,
            goal_node: None,
        };
        RecordedGraph::new(graph, poses).unwrap()
    }

    #[test]
    fn distance_to_edges_measures_to_segments_and_lone_nodes() {
        let g = l_shaped();
        // Above the middle of the edge 0-1.
        assert!((g.distance_to_edges(Vec2::new(1.0, 0.3)) - 0.3).abs() < 1e-6);
        // Beyond the edge's end: the distance to its end point.
        assert!((g.distance_to_edges(Vec2::new(-0.3, -0.4)) - 0.5).abs() < 1e-6);
        // Nearer the lone node 2 than any edge.
        assert!((g.distance_to_edges(Vec2::new(2.0, 1.7)) - 0.3).abs() < 1e-6);
        let empty = RecordedGraph::new(
            NavGraph {
                map: TopoMap::new(),
                edge_view: BTreeMap::new(),
                views: 1,
                goal_node: None,
            },
            Vec::new(),
        )
        .unwrap();
        assert!(empty.distance_to_edges(Vec2::ZERO).is_nan());
    }

    #[test]
    fn heading_off_is_against_the_nearest_node() {
        let g = l_shaped();
        let off = g.heading_off_deg(Pose2::new(0.1, 0.0, -std::f32::consts::FRAC_PI_2));
        assert!((off - 90.0).abs() < 1e-3, "{off}");
        let off = g.heading_off_deg(Pose2::new(1.9, 1.9, std::f32::consts::PI));
        assert!((off - 180.0).abs() < 1e-3, "{off}");
    }
}
