//! Loading torchvision-named weights, written here as safetensors files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::store::{ModuleSnapshot, bridge};
use burn::tensor::{Device, Distribution, Tensor};
use roamflow_encoder::{
    EfficientNet, EfficientNetConfig, EncoderError, NormKind, StemAdaptation, load_torchvision,
    torchvision_keys,
};

/// A minimal safetensors writer (F32 only): 8-byte header length, JSON header, data.
fn write_safetensors(path: &Path, tensors: &BTreeMap<String, (Vec<usize>, Vec<f32>)>) {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, (shape, values)) in tensors {
        let start = data.len();
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(name.clone(), serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}));
    }
    let mut h = serde_json::to_vec(&serde_json::Value::Object(header)).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(data);
    std::fs::write(path, out).unwrap();
}

/// The backbone's tensors under torchvision's names, plus a classifier and counters.
fn torchvision_state(net: &EfficientNet) -> BTreeMap<String, (Vec<usize>, Vec<f32>)> {
    let ours: BTreeMap<String, _> = net
        .collect(None, None, true)
        .into_iter()
        .map(|t| (t.name.clone(), t))
        .collect();
    let mut out = BTreeMap::new();
    for (burn_path, key) in torchvision_keys(net) {
        let t = &ours[&burn_path];
        let values: Vec<f32> = bridge::to_data(t).unwrap().try_to_vec::<f32>().unwrap();
        out.insert(key, (t.shape.to_vec(), values));
    }
    out.insert(
        "classifier.1.weight".into(),
        (vec![10, net.feature_dim], vec![0.5; 10 * net.feature_dim]),
    );
    out.insert(
        "features.0.1.num_batches_tracked".into(),
        (vec![], vec![3.0]),
    );
    out
}

fn tiny(in_channels: usize, seed: u64) -> EfficientNetConfig {
    EfficientNetConfig {
        in_channels,
        width_mult: 0.25,
        depth_mult: 0.25,
        seed,
        ..Default::default()
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roamflow-encoder-tv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn features(net: &EfficientNet, x: Tensor<4>) -> Vec<f32> {
    net.forward(x)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()
}

#[test]
fn b0_key_names_follow_torchvision() {
    let net = EfficientNetConfig::b0(3).init(&Device::flex()).unwrap();
    let keys: BTreeMap<String, String> = torchvision_keys(&net)
        .into_iter()
        .map(|(a, b)| (b, a))
        .collect();
    for key in [
        "features.0.0.weight",
        "features.0.1.weight",
        "features.0.1.running_var",
        "features.1.0.block.0.0.weight", // stage 1 has no expansion: block.0 is depthwise
        "features.1.0.block.1.fc1.weight",
        "features.1.0.block.2.1.bias",
        "features.2.0.block.0.0.weight", // expansion
        "features.2.1.block.2.fc2.bias",
        "features.6.3.block.3.1.running_mean",
        "features.7.0.block.3.0.weight",
        "features.8.0.weight",
        "features.8.1.bias",
    ] {
        assert!(keys.contains_key(key), "{key}");
    }
    assert!(!keys.contains_key("features.1.0.block.3.0.weight"));
    // Non-statistics tensors add up to the torchvision feature extractor's parameter count.
    let shapes: BTreeMap<String, Vec<usize>> = net
        .collect(None, None, true)
        .into_iter()
        .map(|t| (t.name.clone(), t.shape.to_vec()))
        .collect();
    let params: usize = keys
        .iter()
        .filter(|(k, _)| !k.contains("running_"))
        .map(|(_, b)| shapes[b].iter().product::<usize>())
        .sum();
    assert_eq!(params, 4_007_548);
}

#[test]
fn safetensors_round_trip_reproduces_features() {
    let device = Device::flex();
    let source = tiny(3, 1).init(&device).unwrap();
    let path = temp("rgb.safetensors");
    write_safetensors(&path, &torchvision_state(&source));
    let mut target = tiny(3, 2).init(&device).unwrap();
    device.seed(0);
    let x = Tensor::<4>::random([2, 3, 32, 32], Distribution::Normal(0.0, 1.0), &device);
    assert_ne!(features(&source, x.clone()), features(&target, x.clone()));
    let report = load_torchvision(&mut target, &path).unwrap();
    assert_eq!(report.stem, StemAdaptation::None);
    assert_eq!(report.loaded, torchvision_keys(&target).len());
    assert_eq!(
        report.ignored,
        vec![
            "classifier.1.weight".to_string(),
            "features.0.1.num_batches_tracked".to_string()
        ]
    );
    assert_eq!(features(&source, x.clone()), features(&target, x));
}

#[test]
fn stem_is_adapted_to_depth_and_obs_goal_inputs() {
    let device = Device::flex();
    let source = tiny(3, 1).init(&device).unwrap();
    let state = torchvision_state(&source);
    let path = temp("adapt.safetensors");
    write_safetensors(&path, &state);
    let (_, rgb) = &state["features.0.0.weight"];

    let mut depth = tiny(1, 5).init(&device).unwrap();
    let report = load_torchvision(&mut depth, &path).unwrap();
    assert_eq!(report.stem, StemAdaptation::Averaged { from: 3 });
    assert!(report.to_string().contains("averaged"));
    let w: Vec<f32> = depth
        .stem
        .conv
        .weight
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    for o in 0..8 {
        for p in 0..9 {
            let mean =
                (rgb[(o * 3) * 9 + p] + rgb[(o * 3 + 1) * 9 + p] + rgb[(o * 3 + 2) * 9 + p]) / 3.0;
            assert!((w[o * 9 + p] - mean).abs() < 1e-6);
        }
    }
    // Averaged filters: a 1-channel image `g` through the depth net equals `g / 3` in each
    // of R, G and B through the RGB net.
    device.seed(1);
    let gray = Tensor::<4>::random([1, 1, 32, 32], Distribution::Normal(0.0, 1.0), &device);
    let (a, b) = (
        features(&depth, gray.clone()),
        features(&source, gray.repeat_dim(1, 3).div_scalar(3.0)),
    );
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4));

    let mut goal = tiny(6, 5).init(&device).unwrap();
    let report = load_torchvision(&mut goal, &path).unwrap();
    assert_eq!(
        report.stem,
        StemAdaptation::Repeated {
            from: 3,
            to: 6,
            scale: 0.5
        }
    );
    let rgb_img = Tensor::<4>::random([1, 3, 32, 32], Distribution::Normal(0.0, 1.0), &device);
    let stacked = Tensor::cat(vec![rgb_img.clone(), rgb_img.clone()], 1);
    let (a, b) = (features(&goal, stacked), features(&source, rgb_img));
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4));
}

#[test]
fn missing_and_misshapen_tensors_name_the_key() {
    let device = Device::flex();
    let source = tiny(3, 1).init(&device).unwrap();
    let mut state = torchvision_state(&source);
    state.remove("features.3.0.block.2.fc1.bias");
    let path = temp("missing.safetensors");
    write_safetensors(&path, &state);
    let mut target = tiny(3, 2).init(&device).unwrap();
    let err = load_torchvision(&mut target, &path).unwrap_err();
    assert!(
        matches!(&err, EncoderError::MissingWeight { key } if key == "features.3.0.block.2.fc1.bias"),
        "{err}"
    );
    assert!(err.to_string().contains("features.3.0.block.2.fc1.bias"));

    let mut state = torchvision_state(&source);
    let (shape, values) = state.get_mut("features.8.1.running_var").unwrap();
    shape[0] += 1;
    values.push(1.0);
    let path = temp("shape.safetensors");
    write_safetensors(&path, &state);
    let err = load_torchvision(&mut target, &path).unwrap_err();
    assert!(
        matches!(&err, EncoderError::WeightShape { key, .. } if key == "features.8.1.running_var"),
        "{err}"
    );

    // Width mismatch (B0-sized file into a width-0.5 net) fails on the first tensor.
    let mut half = EfficientNetConfig {
        width_mult: 0.5,
        depth_mult: 0.25,
        ..Default::default()
    }
    .init(&device)
    .unwrap();
    assert!(matches!(
        load_torchvision(&mut half, temp("rgb-missing-file.pth")),
        Err(EncoderError::WeightFile { .. })
    ));
    let err = load_torchvision(&mut half, temp("missing.safetensors")).unwrap_err();
    assert!(matches!(err, EncoderError::WeightShape { .. }), "{err}");

    let mut gn = EfficientNetConfig {
        norm: NormKind::Group,
        ..tiny(3, 0)
    }
    .init(&device)
    .unwrap();
    assert!(matches!(
        load_torchvision(&mut gn, &path),
        Err(EncoderError::UnsupportedNorm(_))
    ));
    std::fs::write(temp("garbage.pth"), b"not a pickle").unwrap();
    assert!(matches!(
        load_torchvision(&mut target, temp("garbage.pth")),
        Err(EncoderError::WeightFile { .. })
    ));
}
