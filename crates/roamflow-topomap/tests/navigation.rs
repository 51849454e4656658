//! Localization, subgoal selection and navigator errors on hand-built maps.

use std::cell::Cell;

use roamflow_topomap::{
    BoxError, DistanceModel, Navigator, NavigatorConfig, PairwiseDistance, Pose, TopoMap,
    TopoMapError,
};

type P = [f32; 2];

/// Waypoint stride of the toy distance model, in metres: one metre is 4 strides, so the
/// default `close_threshold` of 3 strides is 0.75 m.
const STRIDE: f32 = 0.25;

fn metres(a: &P, b: &P) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// An exact model: the true distance (in strides) from the observed position to the node's.
fn exact() -> PairwiseDistance<impl FnMut(&P, &P) -> f32> {
    PairwiseDistance(|obs: &P, img: &P| metres(obs, img) / STRIDE)
}

fn traversal(points: impl IntoIterator<Item = P>) -> Vec<(P, Option<Pose>)> {
    points
        .into_iter()
        .map(|p| (p, Some(Pose::new(p[0], p[1], 0.0))))
        .collect()
}

/// An L-shaped corridor with a branch, one node per metre:
/// A = ids 0..=6 along y = 0 from x = 0 to 6; C = ids 7..=9, a branch down from (3, -1) to
/// (3, -3); B = ids 10..=15 up from (6, 1) to (6, 6). Joined where they meet (A3–C0, A6–B0).
fn l_corridor() -> TopoMap<P> {
    let mut map = TopoMap::new();
    map.add_traversal(traversal((0..=6).map(|i| [i as f32, 0.0])));
    map.add_traversal(traversal((1..=3).map(|i| [3.0, -(i as f32)])));
    map.add_traversal(traversal((1..=6).map(|i| [6.0, i as f32])));
    let added = map
        .connect_by(|a, b| (a.pose?.distance_to(&b.pose?) <= 1.2).then_some(1.0))
        .unwrap();
    assert_eq!(added, 2);
    map
}

/// The node nearest to `p` by the true distance, lowest id on ties.
fn nearest(map: &TopoMap<P>, p: &P) -> usize {
    let mut best = 0;
    for n in map.nodes() {
        if metres(p, &n.image) < metres(p, &map.nodes()[best].image) {
            best = n.id;
        }
    }
    best
}

#[test]
fn walking_the_shortest_path_yields_its_nodes_as_subgoals() {
    let map = l_corridor();
    let mut model = exact();
    let mut nav = Navigator::new(NavigatorConfig::default()).unwrap();

    // The goal image was taken at the top of B; the agent starts at the end of the branch.
    let goal = nav.localize_goal(&map, &mut model, &[6.05, 5.9]).unwrap();
    assert_eq!(goal.node, 15);
    let start = [3.0, -3.0];
    let expected = vec![9, 8, 7, 3, 4, 5, 6, 10, 11, 12, 13, 14, 15];
    assert_eq!(map.shortest_path(9, 15).unwrap().unwrap().nodes, expected);

    // Walk along the true path in 0.25 m steps.
    let mut positions = vec![start];
    for w in expected.windows(2) {
        let (a, b) = (map.node(w[0]).unwrap().image, map.node(w[1]).unwrap().image);
        for k in 1..=4 {
            let t = k as f32 / 4.0;
            positions.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }

    let mut subgoals: Vec<usize> = Vec::new();
    let mut last_index = 0;
    let mut reached = false;
    for (step, p) in positions.iter().enumerate() {
        let sub = if step == 0 {
            nav.start(&map, &mut model, p, goal.node).unwrap()
        } else {
            nav.update(&map, &mut model, p).unwrap()
        };
        assert_eq!(sub.current, nearest(&map, p), "localization at {p:?}");
        assert_eq!(nav.current(), Some(sub.current));
        assert_eq!(
            sub.path,
            map.shortest_path(sub.current, 15).unwrap().unwrap().nodes
        );
        let index = expected
            .iter()
            .position(|&n| n == sub.node)
            .expect("subgoal off the path");
        assert!(index >= last_index, "subgoal went back at {p:?}");
        last_index = index;
        assert_eq!(
            sub.distance_to_subgoal,
            metres(p, &map.node(sub.node).unwrap().image) / STRIDE
        );
        // The goal is reached exactly when within close_threshold (0.75 m) of it.
        assert_eq!(sub.reached_goal, metres(p, &[6.0, 6.0]) < 0.75, "at {p:?}");
        if subgoals.last() != Some(&sub.node) {
            subgoals.push(sub.node);
        }
        if sub.reached_goal {
            reached = true;
            break;
        }
    }
    assert!(reached);
    // Node by node: every node after the start, in order, none skipped.
    assert_eq!(subgoals, expected[1..]);
}

/// A straight traversal of `n` nodes, one per metre along x.
fn line(n: usize) -> TopoMap<P> {
    let mut map = TopoMap::new();
    map.add_traversal(traversal((0..n).map(|i| [i as f32, 0.0])));
    map
}

/// The exact model, except that it claims the observation is on top of `liar`.
fn lying_about(liar: P) -> PairwiseDistance<impl FnMut(&P, &P) -> f32> {
    PairwiseDistance(move |obs: &P, img: &P| {
        if *img == liar {
            0.0
        } else {
            metres(obs, img) / STRIDE
        }
    })
}

#[test]
fn localization_is_restricted_to_the_hop_window() {
    let map = line(12);
    let mut nav = Navigator::new(NavigatorConfig::default()).unwrap();
    nav.start(&map, &mut exact(), &[0.0, 0.0], 11).unwrap();

    // Node 10 "looks" closer, but it is 10 hops from the last estimate (node 0).
    let sub = nav
        .update(&map, &mut lying_about([10.0, 0.0]), &[1.1, 0.0])
        .unwrap();
    assert_eq!(sub.current, 1);
    // Node 4 is within 4 hops of node 1: there the lie wins, as it should.
    let sub = nav
        .update(&map, &mut lying_about([4.0, 0.0]), &[1.1, 0.0])
        .unwrap();
    assert_eq!(sub.current, 4);
    // A global localization (start) is fooled by node 10, which shows the window mattered.
    let sub = nav
        .start(&map, &mut lying_about([10.0, 0.0]), &[1.1, 0.0], 11)
        .unwrap();
    assert_eq!(sub.current, 10);
}

#[test]
fn window_follows_hops_across_interleaved_traversals() {
    // Traversal A (ids 0..=5) along y = 0 and traversal B (ids 6..=11) along y = 1, joined
    // only at their x = 0 ends (0–6).
    let mut map = TopoMap::new();
    map.add_traversal(traversal((0..6).map(|i| [i as f32, 0.0])));
    map.add_traversal(traversal((0..6).map(|i| [i as f32, 1.0])));
    map.add_edge(0, 6, 1.0).unwrap();
    let mut nav = Navigator::new(NavigatorConfig {
        radius: 2,
        ..NavigatorConfig::default()
    })
    .unwrap();
    nav.start(&map, &mut exact(), &[0.0, 0.0], 11).unwrap();

    // Node 3 is 3 ids but also 3 hops away: outside the window despite the lie.
    assert_eq!(
        nav.update(&map, &mut lying_about([3.0, 0.0]), &[0.3, 0.0])
            .unwrap()
            .current,
        0
    );
    // Node 7 has a larger id than anything an index window of ±2 would allow, but is 2 hops away.
    assert_eq!(
        nav.update(&map, &mut lying_about([1.0, 1.0]), &[0.3, 0.0])
            .unwrap()
            .current,
        7
    );
}

#[test]
fn relocalizes_globally_when_lost() {
    let map = line(12);
    let config = NavigatorConfig {
        relocalize_above: Some(8.0),
        ..NavigatorConfig::default()
    };
    let mut lost = Navigator::new(config).unwrap();
    let mut plain = Navigator::new(NavigatorConfig::default()).unwrap();
    for nav in [&mut lost, &mut plain] {
        nav.start(&map, &mut exact(), &[0.0, 0.0], 11).unwrap();
    }
    // Kidnapped to x = 9: every node in the window is ≥ 5 m = 20 strides away.
    assert_eq!(
        lost.update(&map, &mut exact(), &[9.0, 0.0])
            .unwrap()
            .current,
        9
    );
    assert_eq!(
        plain
            .update(&map, &mut exact(), &[9.0, 0.0])
            .unwrap()
            .current,
        4
    );
}

#[test]
fn subgoal_beyond_the_window_is_scored() {
    // Radius 0: only the current estimate is scored in the window; the subgoal (the next
    // node, once the current one is close) must be scored separately.
    let map = line(4);
    let mut nav = Navigator::new(NavigatorConfig {
        radius: 0,
        ..NavigatorConfig::default()
    })
    .unwrap();
    nav.start(&map, &mut exact(), &[0.0, 0.0], 3).unwrap();
    let sub = nav.update(&map, &mut exact(), &[0.2, 0.0]).unwrap();
    assert_eq!((sub.current, sub.node), (0, 1));
    assert_eq!(sub.distance_to_subgoal, 0.8 / STRIDE);
    assert!(!sub.reached_goal);
}

#[test]
fn subgoal_advances_only_below_the_threshold() {
    let map = line(4);
    let mut nav = Navigator::new(NavigatorConfig::default()).unwrap();
    let sub = nav.start(&map, &mut exact(), &[0.0, 0.0], 3).unwrap();
    assert_eq!((sub.current, sub.node), (0, 1));
    // Node 1 is exactly 3 strides away: not below the threshold, so it stays the subgoal.
    let sub = nav.update(&map, &mut exact(), &[0.25, 0.0]).unwrap();
    assert_eq!(
        (sub.current, sub.node, sub.distance_to_subgoal),
        (0, 1, 3.0)
    );
    // Slightly closer, and the subgoal moves on although the agent is still nearest node 0.
    let sub = nav.update(&map, &mut exact(), &[0.3, 0.0]).unwrap();
    assert_eq!((sub.current, sub.node), (0, 2));
}

#[test]
fn global_localization_is_batched() {
    let map = line(10);
    let calls = Cell::new(Vec::new());
    let mut model = |obs: &P, images: &[&P]| -> Result<Vec<f32>, BoxError> {
        let mut c = calls.take();
        c.push(images.len());
        calls.set(c);
        Ok(images.iter().map(|img| metres(obs, img)).collect())
    };
    let nav = Navigator::new(NavigatorConfig {
        batch_size: 3,
        ..NavigatorConfig::default()
    })
    .unwrap();
    assert_eq!(
        nav.localize_goal(&map, &mut model, &[7.2, 0.3])
            .unwrap()
            .node,
        7
    );
    assert_eq!(calls.take(), vec![3, 3, 3, 1]);
}

/// A model that always returns the given answer.
struct Fixed(Result<Vec<f32>, String>);

impl DistanceModel<P, P> for Fixed {
    fn distances(&mut self, _: &P, _: &[&P]) -> Result<Vec<f32>, BoxError> {
        self.0.clone().map_err(Into::into)
    }
}

#[test]
fn navigator_errors() {
    let map = line(3);
    let mut nav = Navigator::new(NavigatorConfig::default()).unwrap();

    assert!(matches!(
        nav.update(&map, &mut exact(), &[0.0, 0.0]),
        Err(TopoMapError::NotStarted)
    ));
    assert!(matches!(
        nav.start(&map, &mut exact(), &[0.0, 0.0], 3),
        Err(TopoMapError::UnknownNode { id: 3, len: 3 })
    ));
    let empty = TopoMap::<P>::new();
    assert!(matches!(
        nav.start(&empty, &mut exact(), &[0.0, 0.0], 0),
        Err(TopoMapError::EmptyMap)
    ));
    assert!(matches!(
        nav.localize_goal(&empty, &mut exact(), &[0.0, 0.0]),
        Err(TopoMapError::EmptyMap)
    ));

    // Wrong count, NaN, and a failing model.
    let err = nav
        .start(&map, &mut Fixed(Ok(vec![1.0, 2.0])), &[0.0, 0.0], 2)
        .unwrap_err();
    assert!(
        matches!(
            err,
            TopoMapError::DistanceCount {
                expected: 3,
                got: 2
            }
        ),
        "{err}"
    );
    let err = nav
        .localize_goal(&map, &mut Fixed(Ok(vec![1.0, f32::NAN, 2.0])), &[0.0, 0.0])
        .unwrap_err();
    assert!(
        matches!(err, TopoMapError::NanDistance { node: 1 }),
        "{err}"
    );
    let err = nav
        .start(
            &map,
            &mut Fixed(Err("out of memory".into())),
            &[0.0, 0.0],
            2,
        )
        .unwrap_err();
    assert!(matches!(err, TopoMapError::Model(_)));
    assert!(err.to_string().contains("out of memory"), "{err}");
    assert_eq!(nav.current(), None, "failed starts change nothing");

    // A goal on a disconnected part of the map.
    let mut split = line(3);
    let island = split.add_node([10.0, 10.0], None);
    let err = nav
        .start(&split, &mut exact(), &[0.0, 0.0], island)
        .unwrap_err();
    assert!(
        matches!(err, TopoMapError::NoPath { from: 0, to: 3 }),
        "{err}"
    );
    assert_eq!((nav.current(), nav.goal()), (None, None));

    // After a good start, a failing update leaves the estimate where it was.
    nav.start(&map, &mut exact(), &[2.0, 0.0], 0).unwrap();
    assert!(
        nav.update(&map, &mut Fixed(Ok(vec![])), &[1.0, 0.0])
            .is_err()
    );
    assert_eq!((nav.current(), nav.goal()), (Some(2), Some(0)));
    // The map shrank under the navigator: an error, not a panic.
    let err = nav.update(&line(2), &mut exact(), &[1.0, 0.0]).unwrap_err();
    assert!(
        matches!(err, TopoMapError::UnknownNode { id: 2, .. }),
        "{err}"
    );

    assert!(matches!(
        Navigator::new(NavigatorConfig {
            batch_size: 0,
            ..NavigatorConfig::default()
        }),
        Err(TopoMapError::InvalidConfig(_))
    ));
    assert!(
        Navigator::new(NavigatorConfig {
            close_threshold: f32::NAN,
            ..NavigatorConfig::default()
        })
        .is_err()
    );
}
