//! MeanFlow against flow matching on eight Gaussians, at a budget of a few seconds.

use burn::tensor::Device;
use roamflow_meanflow::Sampler;
use roamflow_meanflow::toy::{ToyConfig, run_comparison};

#[test]
fn meanflow_one_step_beats_flow_matching_one_step() {
    let config = ToyConfig::tiny();
    let start = std::time::Instant::now();
    let report = run_comparison(&config, &Device::flex(), &mut |_, _, _| {}).unwrap();
    eprintln!("{}", report.table());
    eprintln!(
        "training: {:.1} s MeanFlow, {:.1} s flow matching; total {:.1} s",
        report.train_seconds.0,
        report.train_seconds.1,
        start.elapsed().as_secs_f64()
    );
    let get = |o: &str, s: Sampler| report.get(o, s).unwrap().distance;
    let mf1 = get("MeanFlow", Sampler::MeanFlow { steps: 1 });
    let mf2 = get("MeanFlow", Sampler::MeanFlow { steps: 2 });
    let fm1 = get("FlowMatching", Sampler::Euler { steps: 1 });
    // Measured with seeds 0..=3 at this budget: MeanFlow 1-step 0.24-0.35, flow matching
    // 1-step 0.68-0.74 (ratio 0.33-0.50); the data floor is 0.18.
    assert!(
        mf1 < 0.6 * fm1,
        "MeanFlow 1-step {mf1} is not clearly better than flow matching 1-step {fm1}"
    );
    assert!(
        mf2 < 0.6 * fm1,
        "MeanFlow 2-step {mf2} vs flow matching 1-step {fm1}"
    );
    assert!(
        report.data_vs_data < mf1,
        "the data floor is below every model"
    );
}
