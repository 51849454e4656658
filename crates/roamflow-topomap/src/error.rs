//! The crate's error type.

/// The error a [`DistanceModel`](crate::DistanceModel) may return; kept as the source of
/// [`TopoMapError::Model`].
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Everything that can go wrong when building, planning on, or navigating a [`TopoMap`](crate::TopoMap).
#[derive(Debug, thiserror::Error)]
pub enum TopoMapError {
    /// A node id that the map does not hold.
    #[error("unknown node {id} (the map has {len} nodes)")]
    UnknownNode {
        /// The offending id.
        id: usize,
        /// Number of nodes in the map.
        len: usize,
    },
    /// An edge cost that is NaN, infinite or negative (Dijkstra needs finite costs ≥ 0).
    #[error("invalid cost {cost} for edge {a}–{b}: costs must be finite and non-negative")]
    InvalidCost {
        /// One end of the edge.
        a: usize,
        /// The other end.
        b: usize,
        /// The rejected cost.
        cost: f32,
    },
    /// An edge from a node to itself.
    #[error("self-loop on node {id}")]
    SelfLoop {
        /// The node.
        id: usize,
    },
    /// Localization was asked of a map without nodes.
    #[error("the map is empty")]
    EmptyMap,
    /// The graph holds no path between the two nodes (it is disconnected).
    #[error("no path from node {from} to node {to}")]
    NoPath {
        /// Start of the search (the localized node).
        from: usize,
        /// End of the search (the goal node).
        to: usize,
    },
    /// The distance model itself failed.
    #[error("distance model failed: {0}")]
    Model(#[source] BoxError),
    /// The distance model returned a different number of distances than images it was given.
    #[error("distance model returned {got} distances for {expected} images")]
    DistanceCount {
        /// Number of images passed.
        expected: usize,
        /// Number of distances returned.
        got: usize,
    },
    /// The distance model returned NaN for a node.
    #[error("distance model returned NaN for node {node}")]
    NanDistance {
        /// The node whose distance was NaN.
        node: usize,
    },
    /// [`Navigator::update`](crate::Navigator::update) was called before
    /// [`Navigator::start`](crate::Navigator::start).
    #[error("the navigator has not been started")]
    NotStarted,
    /// A [`NavigatorConfig`](crate::NavigatorConfig) value out of range.
    #[error("invalid navigator config: {0}")]
    InvalidConfig(&'static str),
}

/// Result alias for this crate.
pub type Result<T, E = TopoMapError> = std::result::Result<T, E>;
