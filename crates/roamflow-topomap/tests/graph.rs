//! Graph construction, shortest paths (against brute force), hop windows and serde.

use roamflow_topomap::{Edge, Pose, TopoMap, TopoMapError};

/// SplitMix64: a tiny seeded generator, so the tests need no `rand`.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn random_graph(rng: &mut SplitMix, n: usize) -> TopoMap<()> {
    let mut map = TopoMap::new();
    for _ in 0..n {
        map.add_node((), None);
    }
    for a in 0..n {
        for b in a + 1..n {
            if rng.below(100) < 35 {
                // Small integer costs (zero included): float sums are exact and ties are
                // frequent, which exercises the tie-break.
                map.add_edge(a, b, rng.below(4) as f32).unwrap();
            }
        }
    }
    map
}

/// The optimum by enumeration of all simple paths: min cost, then fewest edges, then the
/// lexicographically smallest id sequence. Also returns how many paths share the optimal
/// (cost, edges), i.e. how many the tie-break had to choose from.
fn brute_force(map: &TopoMap<()>, from: usize, to: usize) -> Option<(Vec<usize>, f32, usize)> {
    fn dfs(
        map: &TopoMap<()>,
        to: usize,
        path: &mut Vec<usize>,
        cost: f32,
        all: &mut Vec<(f32, Vec<usize>)>,
    ) {
        let cur = *path.last().unwrap();
        if cur == to {
            all.push((cost, path.clone()));
            return;
        }
        for &(next, c) in map.neighbours(cur).unwrap() {
            if !path.contains(&next) {
                path.push(next);
                dfs(map, to, path, cost + c, all);
                path.pop();
            }
        }
    }
    let mut all = Vec::new();
    dfs(map, to, &mut vec![from], 0.0, &mut all);
    let key = |(c, p): &(f32, Vec<usize>)| (*c, p.len());
    let (cost, nodes) = all
        .iter()
        .min_by(|x, y| {
            key(x)
                .partial_cmp(&key(y))
                .unwrap()
                .then_with(|| x.1.cmp(&y.1))
        })?
        .clone();
    let ties = all.iter().filter(|x| key(x) == (cost, nodes.len())).count();
    Some((nodes, cost, ties))
}

#[test]
fn dijkstra_matches_brute_force_on_random_graphs() {
    let mut rng = SplitMix(0x5EED);
    let (mut checked, mut unreachable, mut tied) = (0, 0, 0);
    for _ in 0..300 {
        let n = 2 + rng.below(6) as usize;
        let map = random_graph(&mut rng, n);
        for from in 0..n {
            for to in 0..n {
                let got = map.shortest_path(from, to).unwrap();
                let want = brute_force(&map, from, to);
                match (&got, &want) {
                    (None, None) => unreachable += 1,
                    (Some(p), Some((nodes, cost, ties))) => {
                        assert_eq!(
                            &p.nodes,
                            nodes,
                            "{from}->{to} in {:?}",
                            map.edges().collect::<Vec<_>>()
                        );
                        assert_eq!(p.cost, *cost);
                        checked += 1;
                        tied += usize::from(*ties > 1);
                    }
                    _ => panic!("reachability differs for {from}->{to}: {got:?} vs {want:?}"),
                }
            }
        }
    }
    // The random graphs must actually exercise both outcomes and the tie-break.
    assert!(checked > 1000, "checked {checked}");
    assert!(unreachable > 100, "unreachable {unreachable}");
    assert!(tied > 10, "tied {tied}");
}

#[test]
fn tie_break_prefers_fewer_edges_then_lower_ids() {
    // Diamond 0-{1,2}-3, all costs 1, and a 0-4-5-3 detour of cost 0.5+0.5+1 = 2 with more edges.
    let mut map = TopoMap::new();
    for _ in 0..6 {
        map.add_node((), None);
    }
    for (a, b, c) in [
        (0, 2, 1.0),
        (2, 3, 1.0),
        (0, 1, 1.0),
        (1, 3, 1.0),
        (0, 4, 0.5),
        (4, 5, 0.5),
        (5, 3, 1.0),
    ] {
        map.add_edge(a, b, c).unwrap();
    }
    let p = map.shortest_path(0, 3).unwrap().unwrap();
    assert_eq!(p.nodes, vec![0, 1, 3]);
    assert_eq!(p.cost, 2.0);
    // And the reverse direction is deterministic too.
    assert_eq!(
        map.shortest_path(3, 0).unwrap().unwrap().nodes,
        vec![3, 1, 0]
    );
    assert_eq!(map.shortest_path(2, 2).unwrap().unwrap().nodes, vec![2]);
}

#[test]
fn traversals_are_chained_and_connected_only_across_traversals() {
    let mut map = TopoMap::new();
    let a = map.add_traversal((0..4).map(|i| (i, Some(Pose::new(i as f32, 0.0, 0.0)))));
    let b = map.add_traversal((0..4).map(|i| (10 + i, Some(Pose::new(i as f32, 0.5, 0.0)))));
    assert_eq!(a, vec![0, 1, 2, 3]);
    assert_eq!(b, vec![4, 5, 6, 7]);
    assert!(map.add_traversal(std::iter::empty()).is_empty());
    assert_eq!(map.edge_count(), 6);
    assert_eq!(map.node(5).unwrap().image, 11);
    assert_ne!(
        map.node(0).unwrap().traversal,
        map.node(4).unwrap().traversal
    );

    // Within 0.9 m: consecutive nodes of one traversal (1 m apart) would not qualify anyway,
    // but pairs like (0, 4) at 0.5 m do; (0, 5) at 1.12 m does not.
    let mut asked_same_traversal = false;
    let added = map
        .connect_by(|x, y| {
            asked_same_traversal |= x.traversal == y.traversal;
            let d = x.pose?.distance_to(&y.pose?);
            (d < 0.9).then_some(d)
        })
        .unwrap();
    assert!(!asked_same_traversal);
    assert_eq!(added, 4);
    assert_eq!(map.edge_cost(2, 6), Some(0.5));
    assert_eq!(map.edge_cost(0, 5), None);
    // Already-adjacent pairs are not offered again.
    assert_eq!(map.connect_by(|_, _| Some(1.0)).unwrap(), 12);
    assert_eq!(map.connect_by(|_, _| Some(1.0)).unwrap(), 0);
}

#[test]
fn connect_by_is_all_or_nothing() {
    let mut map = TopoMap::new();
    map.add_traversal([((), None), ((), None)]);
    map.add_traversal([((), None), ((), None)]);
    let before = map.clone();
    let mut calls = 0;
    let err = map
        .connect_by(|_, _| {
            calls += 1;
            Some(if calls == 3 { f32::NAN } else { 1.0 })
        })
        .unwrap_err();
    assert!(matches!(err, TopoMapError::InvalidCost { .. }), "{err}");
    assert_eq!(map, before);
}

#[test]
fn hops_count_edges_not_ids() {
    // Traversal A: 0..=5, traversal B: 6..=11, joined at 0–6.
    let mut map = TopoMap::new();
    map.add_traversal((0..6).map(|_| ((), None)));
    map.add_traversal((0..6).map(|_| ((), None)));
    map.add_edge(0, 6, 1.0).unwrap();
    assert_eq!(map.within_hops(0, 2).unwrap(), vec![0, 1, 2, 6, 7]);
    assert_eq!(map.within_hops(3, 0).unwrap(), vec![3]);
    let hops = map.hops_from(2).unwrap();
    assert_eq!(hops[11], Some(2 + 1 + 5));
    map.add_node((), None);
    assert_eq!(map.hops_from(2).unwrap()[12], None);
}

#[test]
fn edge_and_id_errors() {
    let mut map = TopoMap::new();
    map.add_traversal([("a", None), ("b", None)]);
    assert!(matches!(
        map.add_edge(0, 2, 1.0),
        Err(TopoMapError::UnknownNode { id: 2, len: 2 })
    ));
    assert!(matches!(
        map.add_edge(7, 0, 1.0),
        Err(TopoMapError::UnknownNode { id: 7, .. })
    ));
    assert!(matches!(
        map.add_edge(1, 1, 1.0),
        Err(TopoMapError::SelfLoop { id: 1 })
    ));
    for cost in [f32::NAN, -0.5, f32::INFINITY] {
        assert!(
            matches!(
                map.add_edge(0, 1, cost),
                Err(TopoMapError::InvalidCost { .. })
            ),
            "{cost}"
        );
    }
    assert_eq!(
        map.edge_cost(0, 1),
        Some(1.0),
        "failed calls change nothing"
    );
    assert!(matches!(
        map.shortest_path(0, 5),
        Err(TopoMapError::UnknownNode { id: 5, .. })
    ));
    assert!(matches!(
        map.shortest_path(9, 0),
        Err(TopoMapError::UnknownNode { id: 9, .. })
    ));
    assert!(map.within_hops(2, 1).is_err());
    assert!(map.hops_from(2).is_err());
    assert!(map.node(2).is_none());
    assert!(map.neighbours(2).is_none());
    let c = map.add_node("c", None);
    assert_eq!(map.shortest_path(0, c).unwrap(), None);
}

#[test]
fn serde_round_trip_and_validation() {
    let mut map = TopoMap::new();
    map.add_traversal([
        ("img/0.png".to_string(), Some(Pose::new(0.0, 0.0, 0.1))),
        ("img/1.png".to_string(), Some(Pose::new(1.0, 0.0, 0.2))),
    ]);
    let c = map.add_node("img/2.png".to_string(), None);
    map.add_edge(1, c, 2.5).unwrap();
    let json = serde_json::to_string(&map).unwrap();
    let back: TopoMap<String> = serde_json::from_str(&json).unwrap();
    assert_eq!(back, map);
    assert_eq!(
        back.edges().collect::<Vec<_>>(),
        vec![
            Edge {
                a: 0,
                b: 1,
                cost: 1.0
            },
            Edge {
                a: 1,
                b: 2,
                cost: 2.5
            }
        ]
    );
    // New traversals after loading do not collide with loaded ones.
    let mut back = back;
    let d = back.add_traversal([("img/3.png".to_string(), None)]);
    assert!(
        back.nodes()[..d[0]]
            .iter()
            .all(|n| n.traversal != back.node(d[0]).unwrap().traversal)
    );

    let node = |id: usize| format!(r#"{{"id":{id},"traversal":0,"image":"x","pose":null}}"#);
    let bad_edge = format!(
        r#"{{"nodes":[{},{}],"edges":[{{"a":0,"b":2,"cost":1.0}}]}}"#,
        node(0),
        node(1)
    );
    assert!(serde_json::from_str::<TopoMap<String>>(&bad_edge).is_err());
    let bad_cost = format!(
        r#"{{"nodes":[{},{}],"edges":[{{"a":0,"b":1,"cost":-1.0}}]}}"#,
        node(0),
        node(1)
    );
    assert!(serde_json::from_str::<TopoMap<String>>(&bad_cost).is_err());
    let bad_id = format!(r#"{{"nodes":[{},{}],"edges":[]}}"#, node(0), node(3));
    assert!(serde_json::from_str::<TopoMap<String>>(&bad_id).is_err());
    let ok = format!(
        r#"{{"nodes":[{},{}],"edges":[{{"a":1,"b":0,"cost":1.0}}]}}"#,
        node(0),
        node(1)
    );
    assert_eq!(
        serde_json::from_str::<TopoMap<String>>(&ok)
            .unwrap()
            .edge_count(),
        1
    );
}
