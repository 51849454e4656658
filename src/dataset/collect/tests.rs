//! Tests of the collection: the scene order, the assembled prefix, the checks.

use std::collections::HashSet;

use roamflow_world::Split;

use super::config::CollectConfig;
use super::order::SceneOrder;
use super::outcome::{SceneOutcome, TrajRecord, assemble};

#[test]
fn scene_order_visits_distinct_indices() {
    for (seed, n) in [(0, 1000), (7, 1000), (3, 1_000_000), (11, 1)] {
        let order = SceneOrder::new(seed, n);
        let count = (n as usize).min(1000);
        let seen: HashSet<u64> = (0..count).map(|k| order.index(k)).collect();
        assert_eq!(seen.len(), count, "seed {seed}, n {n}");
        assert!(seen.iter().all(|&i| i < n));
    }
    // Different seeds give different sequences.
    let a = SceneOrder::new(1, 1000);
    let b = SceneOrder::new(2, 1000);
    assert_ne!(
        (0..5).map(|k| a.index(k)).collect::<Vec<_>>(),
        (0..5).map(|k| b.index(k)).collect::<Vec<_>>()
    );
}

#[test]
fn assemble_takes_a_prefix_and_counts_rejections_deterministically() {
    let t = |name: &str, rejected_before| TrajRecord {
        name: name.into(),
        frames: 10,
        rejected_before,
    };
    let config = CollectConfig {
        episodes: 3,
        ..CollectConfig::default()
    };
    let outcomes = vec![
        Some(SceneOutcome {
            name: "a".into(),
            trajectories: vec![t("a0", 1), t("a1", 2)],
            rejected: 2,
        }),
        Some(SceneOutcome {
            name: "b".into(),
            trajectories: vec![],
            rejected: 10,
        }),
        Some(SceneOutcome {
            name: "c".into(),
            trajectories: vec![t("c0", 0), t("c1", 4)],
            rejected: 4,
        }),
        None,
    ];
    let a = assemble(&config, &outcomes);
    assert_eq!(a.trajectories, ["a0", "a1", "c0"]);
    assert_eq!(a.scenes, ["a", "c"]);
    assert_eq!(a.frames, 30);
    assert_eq!(a.rejected, 2 + 10);
}

#[test]
fn validate_rejects_zero_counts_and_too_many_episodes() {
    assert!(CollectConfig::default().validate().is_ok());
    let zero = CollectConfig {
        episodes_per_scene: 0,
        ..CollectConfig::default()
    };
    assert!(
        zero.validate()
            .unwrap_err()
            .to_string()
            .contains("episodes_per_scene")
    );
    let many = CollectConfig {
        split: Split::Val,
        episodes: 5000,
        ..CollectConfig::default()
    };
    assert!(
        many.validate()
            .unwrap_err()
            .to_string()
            .contains("1000 scenes")
    );
}
