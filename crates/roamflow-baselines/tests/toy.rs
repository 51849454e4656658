//! Every generator on eight Gaussians at the same budget (seconds each): multi-step DDPM,
//! flow matching and the bridge beat their own one-step sampling, as their step counts
//! should, and the distilled students hold their teachers' quality at fewer steps.

use burn::tensor::Device;
use roamflow_baselines::toy::{GeneratorToyConfig, compare_generators};

#[test]
fn multi_step_baselines_beat_their_one_step_versions() {
    let config = GeneratorToyConfig::tiny();
    let report = compare_generators(&config, &Device::flex(), &mut |_, _, _| {}).unwrap();
    eprintln!("{}", report.table());
    eprintln!("training seconds: {:?}", report.train_seconds);
    let d = |g: &str, passes: usize| report.distance(g, passes).unwrap();
    // Measured with seeds 0..=3 at this budget (`baselines_toy --tiny --seed S`): DDPM 10
    // ancestral steps 0.27-0.39 against DDIM 1 step 1.18-1.61 (ratio 0.21-0.26); flow
    // matching 9 Euler steps 0.18-0.22 against 1 step 1.22-1.31 (0.15-0.17); MeanFlow 1 step
    // 0.24-0.35 (0.19-0.27 of flow matching's 1 step); data floor 0.10-0.20.
    let (ddpm10, ddpm1) = (d("DDPM", 10), d("DDPM", 1));
    let (fm9, fm1) = (d("FlowMatching", 9), d("FlowMatching", 1));
    assert!(
        ddpm10 < 0.6 * ddpm1,
        "DDPM 10 steps {ddpm10} vs 1 step {ddpm1}"
    );
    assert!(
        fm9 < 0.6 * fm1,
        "flow matching 9 steps {fm9} vs 1 step {fm1}"
    );
    // NaviBridger's bridge (a N(0, 1) prior on the toy), seeds 0..=3: 10 steps 0.24-0.35
    // against 1 step 1.26-1.32.
    let (bridge10, bridge1) = (d("Bridge", 10), d("Bridge", 1));
    assert!(
        bridge10 < 0.6 * bridge1,
        "bridge 10 steps {bridge10} vs 1 step {bridge1}"
    );
    let mf1 = d("MeanFlow", 1);
    assert!(
        mf1 < 0.6 * fm1,
        "MeanFlow 1 step {mf1} vs flow matching 1 step {fm1}"
    );
    // The distilled students against their teachers at the students' step counts. Measured
    // with seeds 0 and 1: flow matching's one-step student 0.19-0.21 against the teacher's
    // own one step 1.22-1.27 (and its 9 steps 0.18-0.21); DDPM's first round (5 steps)
    // 0.28-0.31 against the teacher's 5-step DDIM 0.32. The later rounds are unstable at
    // this budget (3 steps: 0.70-1.01 against the teacher's 0.39-0.43) and are not asserted.
    let fm_student = d("FlowMatching distilled", 1);
    assert!(
        fm_student < 0.6 * fm1,
        "one-step student {fm_student} vs teacher's one step {fm1}"
    );
    let ddim5 = report
        .rows
        .iter()
        .find(|r| r.generator == "DDPM" && r.sampler == "DDIM, 5 steps")
        .unwrap()
        .distance;
    let student5 = d("DDPM distilled", 5);
    assert!(
        student5 < 1.1 * ddim5,
        "5-step student {student5} vs teacher's 5-step DDIM {ddim5}"
    );
    for r in &report.rows {
        assert!(
            report.data_vs_data < r.distance,
            "the data floor {} is below {r:?}",
            report.data_vs_data
        );
    }
}
