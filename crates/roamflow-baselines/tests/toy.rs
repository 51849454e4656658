//! Every generator on eight Gaussians at the same budget (seconds each): multi-step DDPM
//! and flow matching beat their own one-step sampling, as their step counts should.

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
    let mf1 = d("MeanFlow", 1);
    assert!(
        mf1 < 0.6 * fm1,
        "MeanFlow 1 step {mf1} vs flow matching 1 step {fm1}"
    );
    for r in &report.rows {
        assert!(
            report.data_vs_data < r.distance,
            "the data floor {} is below {r:?}",
            report.data_vs_data
        );
    }
}
