//! The topological graph: nodes with a payload (an image, or a path to one), undirected
//! weighted edges, shortest paths and hop windows.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{Result, TopoMapError};

/// Where a node's image was taken. Evaluation-only metadata: the navigator never reads it,
/// but a map builder may use it (with [`TopoMap::connect_by`]) and an evaluation may use it
/// to score where the agent thinks it is.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position along x, in metres.
    pub x: f32,
    /// Position along y, in metres.
    pub y: f32,
    /// Heading, in radians.
    pub yaw: f32,
}

impl Pose {
    /// A pose from its components.
    pub fn new(x: f32, y: f32, yaw: f32) -> Self {
        Self { x, y, yaw }
    }

    /// Euclidean distance between the two positions (heading ignored).
    pub fn distance_to(&self, other: &Pose) -> f32 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// A node of the map: one image of a traversal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Node<I> {
    /// The node's id: its index in the map.
    pub id: usize,
    /// Which traversal the node was recorded on; [`TopoMap::connect_by`] only joins nodes
    /// of different traversals.
    pub traversal: usize,
    /// The payload the distance model compares observations against.
    pub image: I,
    /// Where the image was taken, if known (evaluation only).
    pub pose: Option<Pose>,
}

/// An undirected edge, as listed by [`TopoMap::edges`] (with `a < b`) and as serialized.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Edge {
    /// One end.
    pub a: usize,
    /// The other end.
    pub b: usize,
    /// Traversal cost (1 per edge of a traversal).
    pub cost: f32,
}

/// A shortest path returned by [`TopoMap::shortest_path`].
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// The nodes from start to end, both included.
    pub nodes: Vec<usize>,
    /// Sum of the edge costs along the path.
    pub cost: f32,
}

/// A topological map: nodes holding a payload `I` and undirected edges with a cost.
///
/// Node ids are dense (`0..len()`), assigned in insertion order. Neighbour lists are kept
/// sorted by id so that every traversal of the graph is deterministic.
///
/// Serializes (with serde) as `{ "nodes": [...], "edges": [{a, b, cost}, ...] }`, so a map
/// whose payload is an image path can be saved as JSON; deserializing validates ids and edges.
#[derive(Debug, Clone, PartialEq)]
pub struct TopoMap<I> {
    nodes: Vec<Node<I>>,
    /// `adjacency[a]` lists `(b, cost)`, sorted by `b`; each edge appears at both ends.
    adjacency: Vec<Vec<(usize, f32)>>,
    /// Id the next traversal gets; always one past the largest traversal id in use.
    next_traversal: usize,
}

impl<I> Default for TopoMap<I> {
    fn default() -> Self {
        Self::new()
    }
}

impl<I> TopoMap<I> {
    /// An empty map.
    pub fn new() -> Self {
        Self {
            nodes: Vec::new(),
            adjacency: Vec::new(),
            next_traversal: 0,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the map has no nodes.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Number of (undirected) edges.
    pub fn edge_count(&self) -> usize {
        self.adjacency.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// The node with this id, if any.
    pub fn node(&self, id: usize) -> Option<&Node<I>> {
        self.nodes.get(id)
    }

    /// All nodes, in id order.
    pub fn nodes(&self) -> &[Node<I>] {
        &self.nodes
    }

    /// The neighbours of a node as `(neighbour, cost)`, sorted by neighbour id; `None` for
    /// an unknown id.
    pub fn neighbours(&self, id: usize) -> Option<&[(usize, f32)]> {
        self.adjacency.get(id).map(Vec::as_slice)
    }

    /// The cost of the edge between `a` and `b`, if there is one.
    pub fn edge_cost(&self, a: usize, b: usize) -> Option<f32> {
        let list = self.adjacency.get(a)?;
        list.binary_search_by_key(&b, |&(n, _)| n)
            .ok()
            .map(|i| list[i].1)
    }

    /// All edges once each, with `a < b`, ordered by `(a, b)`.
    pub fn edges(&self) -> impl Iterator<Item = Edge> + '_ {
        self.adjacency.iter().enumerate().flat_map(|(a, list)| {
            list.iter()
                .filter(move |&&(b, _)| a < b)
                .map(move |&(b, cost)| Edge { a, b, cost })
        })
    }

    /// Adds a node on a traversal of its own and returns its id. Use
    /// [`add_traversal`](Self::add_traversal) to add a chain of nodes.
    pub fn add_node(&mut self, image: I, pose: Option<Pose>) -> usize {
        let traversal = self.next_traversal;
        self.next_traversal += 1;
        self.push_node(image, pose, traversal)
    }

    fn push_node(&mut self, image: I, pose: Option<Pose>, traversal: usize) -> usize {
        let id = self.nodes.len();
        self.nodes.push(Node {
            id,
            traversal,
            image,
            pose,
        });
        self.adjacency.push(Vec::new());
        id
    }

    /// Adds (or, if it exists, re-costs) the undirected edge `a`–`b`.
    ///
    /// Errors on an unknown node, a self-loop, or a cost that is NaN, infinite or negative.
    pub fn add_edge(&mut self, a: usize, b: usize, cost: f32) -> Result<()> {
        self.check_edge(a, b, cost)?;
        Self::insert_sorted(&mut self.adjacency[a], b, cost);
        Self::insert_sorted(&mut self.adjacency[b], a, cost);
        Ok(())
    }

    fn check_edge(&self, a: usize, b: usize, cost: f32) -> Result<()> {
        self.check_node(a)?;
        self.check_node(b)?;
        if a == b {
            return Err(TopoMapError::SelfLoop { id: a });
        }
        if !cost.is_finite() || cost < 0.0 {
            return Err(TopoMapError::InvalidCost { a, b, cost });
        }
        Ok(())
    }

    fn insert_sorted(list: &mut Vec<(usize, f32)>, node: usize, cost: f32) {
        match list.binary_search_by_key(&node, |&(n, _)| n) {
            Ok(i) => list[i].1 = cost,
            Err(i) => list.insert(i, (node, cost)),
        }
    }

    pub(crate) fn check_node(&self, id: usize) -> Result<()> {
        if id < self.nodes.len() {
            Ok(())
        } else {
            Err(TopoMapError::UnknownNode {
                id,
                len: self.nodes.len(),
            })
        }
    }

    /// Adds one recorded traversal: its images become new nodes on a new traversal, each
    /// joined to the previous one by an edge of cost 1 (one waypoint stride). Returns the new
    /// ids in order. An empty traversal adds nothing.
    pub fn add_traversal(
        &mut self,
        images_with_poses: impl IntoIterator<Item = (I, Option<Pose>)>,
    ) -> Vec<usize> {
        let traversal = self.next_traversal;
        let mut ids: Vec<usize> = Vec::new();
        for (image, pose) in images_with_poses {
            let id = self.push_node(image, pose, traversal);
            if let Some(&prev) = ids.last() {
                // Fresh, distinct nodes and a unit cost: cannot fail.
                Self::insert_sorted(&mut self.adjacency[prev], id, 1.0);
                Self::insert_sorted(&mut self.adjacency[id], prev, 1.0);
            }
            ids.push(id);
        }
        if !ids.is_empty() {
            self.next_traversal += 1;
        }
        ids
    }

    /// Joins traversals: for every pair of nodes on *different* traversals that are not yet
    /// adjacent, `same_place(a, b)` (called with `a.id < b.id`) returns the cost of an edge
    /// between them, or `None` for no edge. At build time the caller decides, typically from
    /// the poses (e.g. within 1 m and in line of sight). Returns the number of edges added.
    ///
    /// Nodes of the same traversal are never joined, since consecutive waypoints are always
    /// close and shortcuts along one traversal would distort hop counts. All-or-nothing: if
    /// any returned cost is invalid, no edge is added.
    pub fn connect_by(
        &mut self,
        mut same_place: impl FnMut(&Node<I>, &Node<I>) -> Option<f32>,
    ) -> Result<usize> {
        let mut new_edges = Vec::new();
        for (i, a) in self.nodes.iter().enumerate() {
            for b in self.nodes.iter().skip(i + 1) {
                if a.traversal == b.traversal || self.edge_cost(a.id, b.id).is_some() {
                    continue;
                }
                if let Some(cost) = same_place(a, b) {
                    self.check_edge(a.id, b.id, cost)?;
                    new_edges.push((a.id, b.id, cost));
                }
            }
        }
        for &(a, b, cost) in &new_edges {
            Self::insert_sorted(&mut self.adjacency[a], b, cost);
            Self::insert_sorted(&mut self.adjacency[b], a, cost);
        }
        Ok(new_edges.len())
    }

    /// Number of edges on the fewest-edge path from `from` to every node (`None` where
    /// unreachable). Costs are ignored: the navigator's localization window is counted in hops.
    pub fn hops_from(&self, from: usize) -> Result<Vec<Option<usize>>> {
        self.check_node(from)?;
        Ok(self.bfs(from, usize::MAX))
    }

    /// The nodes at most `radius` hops from `center` (the center included), sorted by id.
    ///
    /// Counted along the graph, not by id, since nodes of several traversals interleave.
    pub fn within_hops(&self, center: usize, radius: usize) -> Result<Vec<usize>> {
        self.check_node(center)?;
        let hops = self.bfs(center, radius);
        Ok(hops
            .iter()
            .enumerate()
            .filter_map(|(id, h)| h.map(|_| id))
            .collect())
    }

    /// Breadth-first search from `from`, not expanding past `limit` hops.
    fn bfs(&self, from: usize, limit: usize) -> Vec<Option<usize>> {
        let mut hops = vec![None; self.nodes.len()];
        hops[from] = Some(0);
        let mut queue = VecDeque::from([from]);
        while let Some(cur) = queue.pop_front() {
            let h = hops[cur].unwrap_or(0);
            if h >= limit {
                continue;
            }
            for &(next, _) in &self.adjacency[cur] {
                if hops[next].is_none() {
                    hops[next] = Some(h + 1);
                    queue.push_back(next);
                }
            }
        }
        hops
    }

    /// The cheapest path from `from` to `to` (Dijkstra), or `Ok(None)` if `to` is unreachable.
    ///
    /// Deterministic tie-breaking: among paths of equal cost, the one with fewest edges; among
    /// those, the lexicographically smallest sequence of node ids (lower ids first). Costs are
    /// compared exactly, as floats.
    pub fn shortest_path(&self, from: usize, to: usize) -> Result<Option<Path>> {
        self.check_node(from)?;
        self.check_node(to)?;
        // Search backwards from `to`, then walk forwards from `from` always taking the
        // lowest-id neighbour that lies on an optimal path: that yields the lexicographically
        // smallest optimal sequence, which a forward search with parent pointers would not.
        let dist = self.dijkstra(to);
        let Some((cost, _)) = dist[from] else {
            return Ok(None);
        };
        let mut nodes = vec![from];
        let mut cur = from;
        while cur != to {
            let (c_cur, h_cur) = dist[cur].unwrap_or((f32::INFINITY, 0));
            // The neighbour `n` that set `dist[cur]` satisfies this exactly (same float sum),
            // and hops strictly decrease, so the walk ends at `to` even over zero-cost edges.
            let next = self.adjacency[cur]
                .iter()
                .find_map(|&(n, c)| match dist[n] {
                    Some((c_n, h_n)) if h_n + 1 == h_cur && c_n + c == c_cur => Some(n),
                    _ => None,
                });
            match next {
                Some(n) => {
                    nodes.push(n);
                    cur = n;
                }
                // Unreachable by construction; answered without panicking all the same.
                None => return Ok(None),
            }
        }
        Ok(Some(Path { nodes, cost }))
    }

    /// Dijkstra from `source` with the key `(cost, hops)` compared lexicographically.
    fn dijkstra(&self, source: usize) -> Vec<Option<(f32, usize)>> {
        let mut dist: Vec<Option<(f32, usize)>> = vec![None; self.nodes.len()];
        let mut heap = BinaryHeap::new();
        dist[source] = Some((0.0, 0));
        heap.push(HeapItem {
            cost: 0.0,
            hops: 0,
            node: source,
        });
        while let Some(HeapItem { cost, hops, node }) = heap.pop() {
            // Skip stale entries (lazy deletion).
            if dist[node] != Some((cost, hops)) {
                continue;
            }
            for &(next, c) in &self.adjacency[node] {
                let candidate = (cost + c, hops + 1);
                let better = match dist[next] {
                    None => true,
                    Some(old) => key_cmp(candidate, old) == Ordering::Less,
                };
                if better {
                    dist[next] = Some(candidate);
                    heap.push(HeapItem {
                        cost: candidate.0,
                        hops: candidate.1,
                        node: next,
                    });
                }
            }
        }
        dist
    }

    /// Rebuilds a map from its serialized parts, validating everything.
    fn from_parts(nodes: Vec<Node<I>>, edges: Vec<Edge>) -> std::result::Result<Self, String> {
        for (index, node) in nodes.iter().enumerate() {
            if node.id != index {
                return Err(format!("node at index {index} has id {}", node.id));
            }
        }
        let next_traversal = nodes
            .iter()
            .map(|n| n.traversal.saturating_add(1))
            .max()
            .unwrap_or(0);
        let mut map = Self {
            adjacency: vec![Vec::new(); nodes.len()],
            nodes,
            next_traversal,
        };
        for e in edges {
            map.add_edge(e.a, e.b, e.cost)
                .map_err(|err| err.to_string())?;
        }
        Ok(map)
    }
}

fn key_cmp(a: (f32, usize), b: (f32, usize)) -> Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Min-heap entry for Dijkstra (ordering reversed for `BinaryHeap`).
struct HeapItem {
    cost: f32,
    hops: usize,
    node: usize,
}

impl PartialEq for HeapItem {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for HeapItem {}

impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        key_cmp((other.cost, other.hops), (self.cost, self.hops)).then(other.node.cmp(&self.node))
    }
}

#[derive(Serialize)]
struct RawMapRef<'a, I> {
    nodes: &'a [Node<I>],
    edges: Vec<Edge>,
}

#[derive(Deserialize)]
struct RawMap<I> {
    nodes: Vec<Node<I>>,
    edges: Vec<Edge>,
}

impl<I: Serialize> Serialize for TopoMap<I> {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        RawMapRef {
            nodes: &self.nodes,
            edges: self.edges().collect(),
        }
        .serialize(serializer)
    }
}

impl<'de, I: Deserialize<'de>> Deserialize<'de> for TopoMap<I> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        let raw = RawMap::<I>::deserialize(deserializer)?;
        Self::from_parts(raw.nodes, raw.edges).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_cost_cycle_terminates_and_prefers_fewer_hops() {
        // 0 -0- 1 -0- 2, and 0 -0- 2 directly: the direct edge has fewer hops.
        let mut map = TopoMap::new();
        for _ in 0..3 {
            map.add_node((), None);
        }
        map.add_edge(0, 1, 0.0).unwrap();
        map.add_edge(1, 2, 0.0).unwrap();
        map.add_edge(0, 2, 0.0).unwrap();
        let path = map.shortest_path(0, 2).unwrap().unwrap();
        assert_eq!(path.nodes, vec![0, 2]);
        assert_eq!(path.cost, 0.0);
    }

    #[test]
    fn readding_an_edge_recosts_it() {
        let mut map = TopoMap::new();
        let ids = map.add_traversal([((), None), ((), None)]);
        map.add_edge(ids[1], ids[0], 2.5).unwrap();
        assert_eq!(map.edge_count(), 1);
        assert_eq!(map.edge_cost(0, 1), Some(2.5));
        assert_eq!(map.edge_cost(1, 0), Some(2.5));
    }
}
