//! # roamflow-topomap
//!
//! The topological map RoamFlow navigates on at evaluation time (the NoMaD/ViNT protocol):
//! without global localization, the agent follows a pre-built graph whose nodes hold an image
//! and whose edges join images that follow each other on a recorded traversal.
//!
//! - [`TopoMap`]: nodes with a generic payload `I` (an image, a path to one, an embedding),
//!   undirected weighted edges, [`add_traversal`](TopoMap::add_traversal) to record a chain,
//!   [`connect_by`](TopoMap::connect_by) to join traversals where they pass the same place,
//!   deterministic Dijkstra ([`shortest_path`](TopoMap::shortest_path)) and hop windows.
//!   Serializable with serde (e.g. as JSON with image paths as payload).
//! - [`DistanceModel`]: the learned temporal-distance head, seen through a trait (any
//!   batched closure, or [`PairwiseDistance`] for a per-pair function).
//! - [`Navigator`]: localizes the goal over the whole map, then the agent among the nodes
//!   within [`radius`](NavigatorConfig::radius) hops of its last estimate, plans the shortest
//!   path, and hands out the next node's image as the subgoal once the current one is within
//!   [`close_threshold`](NavigatorConfig::close_threshold).
//!
//! Node [`Pose`]s are evaluation-only metadata: the navigator never reads them. The crate
//! knows nothing about images or the simulator.
//!
//! ## Example
//!
//! ```
//! use roamflow_topomap::*;
//!
//! // One traversal along x, one node per metre; the payload is the position itself.
//! let mut map = TopoMap::new();
//! let ids = map.add_traversal((0..6).map(|i| {
//!     let x = i as f32;
//!     ((x, 0.0), Some(Pose::new(x, 0.0, 0.0)))
//! }));
//! assert_eq!(map.edge_count(), 5);
//!
//! // A toy distance model: metres between the observed and the node's position.
//! let mut model = PairwiseDistance(|obs: &(f32, f32), img: &(f32, f32)| {
//!     (obs.0 - img.0).hypot(obs.1 - img.1)
//! });
//!
//! let config = NavigatorConfig { close_threshold: 0.5, ..NavigatorConfig::default() };
//! let mut nav = Navigator::new(config)?;
//! let goal = nav.localize_goal(&map, &mut model, &(5.1, 0.0))?;
//! assert_eq!(goal.node, ids[5]);
//!
//! // At x = 0.1 the agent is at node 0, which is close, so the subgoal is node 1.
//! let sub = nav.start(&map, &mut model, &(0.1, 0.0), goal.node)?;
//! assert_eq!((sub.current, sub.node), (0, 1));
//! assert_eq!(sub.path, vec![0, 1, 2, 3, 4, 5]);
//!
//! // Further along: localized among the nodes within 4 hops of node 0.
//! let sub = nav.update(&map, &mut model, &(2.9, 0.0))?;
//! assert_eq!((sub.current, sub.node), (3, 4));
//! let sub = nav.update(&map, &mut model, &(5.0, 0.0))?;
//! assert!(sub.reached_goal);
//! # Ok::<(), TopoMapError>(())
//! ```

pub mod error;
pub mod map;
pub mod navigator;

pub use error::{BoxError, Result, TopoMapError};
pub use map::{Edge, Node, Path, Pose, TopoMap};
pub use navigator::{
    DistanceModel, Localization, Navigator, NavigatorConfig, PairwiseDistance, Subgoal,
};
