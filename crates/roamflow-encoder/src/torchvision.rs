//! Loading torchvision `efficientnet_b0` weights into an [`EfficientNet`].
//!
//! The key mapping is written once, in [`torchvision_keys`]: for every tensor of the
//! backbone it gives torchvision's name (`features.0.0.weight`,
//! `features.{s}.{j}.block.{k}.{0|1|fc1|fc2}.*`, `features.8.1.running_var`, ...). BatchNorm's
//! `gamma`/`beta` are torchvision's `weight`/`bias`. `classifier.*` and
//! `*.num_batches_tracked` in the file are ignored.
//!
//! When the backbone's input channel count differs from the file's stem (3), the stem is
//! adapted and the [`LoadReport`] says how:
//! - 1 channel (depth): the mean of the RGB filters;
//! - `c` channels otherwise (6 for observation + goal): the RGB filters repeated
//!   `ceil(c / 3)` times, cut to `c`, and scaled by `3 / c` (timm's `adapt_input_conv`), so
//!   that `c / 3` stacked copies of one image give the original response.

use std::collections::BTreeMap;
use std::path::Path;

use burn::store::{ModuleSnapshot, ModuleStore, PytorchStore, SafetensorsStore, bridge};
use burn::tensor::TensorData;

use crate::efficientnet::{ConvNormAct, EfficientNet, Norm};
use crate::error::{EncoderError, Result};

/// How the stem was adapted to the input channel count.
#[derive(Clone, Debug, PartialEq)]
pub enum StemAdaptation {
    /// The file's stem had the model's channel count.
    None,
    /// One input channel: the mean over the file's input channels.
    Averaged {
        /// The file's input channels.
        from: usize,
    },
    /// Repeated and scaled.
    Repeated {
        /// The file's input channels.
        from: usize,
        /// The model's input channels.
        to: usize,
        /// The factor applied, `from / to`.
        scale: f32,
    },
}

/// What [`load_torchvision`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadReport {
    /// Tensors loaded.
    pub loaded: usize,
    /// The stem adaptation.
    pub stem: StemAdaptation,
    /// Keys in the file the backbone has no use for (classifier, counters).
    pub ignored: Vec<String>,
}

impl std::fmt::Display for LoadReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "loaded {} tensors, ignored {}",
            self.loaded,
            self.ignored.len()
        )?;
        match &self.stem {
            StemAdaptation::None => Ok(()),
            StemAdaptation::Averaged { from } => {
                write!(f, "; stem: averaged the {from} input filters into 1")
            }
            StemAdaptation::Repeated { from, to, scale } => {
                write!(
                    f,
                    "; stem: repeated the {from} input filters to {to} and scaled by {scale}"
                )
            }
        }
    }
}

fn conv_norm_keys(ours: &str, theirs: &str, m: &ConvNormAct, out: &mut Vec<(String, String)>) {
    out.push((format!("{ours}.conv.weight"), format!("{theirs}.0.weight")));
    for (a, b) in [("gamma", "weight"), ("beta", "bias")] {
        out.push((format!("{ours}.norm.{a}"), format!("{theirs}.1.{b}")));
    }
    if let Norm::Batch(_) = m.norm {
        for s in ["running_mean", "running_var"] {
            out.push((format!("{ours}.norm.{s}"), format!("{theirs}.1.{s}")));
        }
    }
}

/// The pairs `(burn path, torchvision key)` for every tensor of `net`.
pub fn torchvision_keys(net: &EfficientNet) -> Vec<(String, String)> {
    let mut out = Vec::new();
    conv_norm_keys("stem", "features.0", &net.stem, &mut out);
    for (s, stage) in net.stages.iter().enumerate() {
        for (j, block) in stage.blocks.iter().enumerate() {
            let ours = format!("stages.{s}.blocks.{j}");
            let theirs = format!("features.{}.{j}.block", s + 1);
            let mut k = 0;
            if let Some(e) = &block.expand {
                conv_norm_keys(
                    &format!("{ours}.expand"),
                    &format!("{theirs}.{k}"),
                    e,
                    &mut out,
                );
                k += 1;
            }
            conv_norm_keys(
                &format!("{ours}.depthwise"),
                &format!("{theirs}.{k}"),
                &block.depthwise,
                &mut out,
            );
            for fc in ["fc1", "fc2"] {
                for p in ["weight", "bias"] {
                    out.push((
                        format!("{ours}.se.{fc}.{p}"),
                        format!("{theirs}.{}.{fc}.{p}", k + 1),
                    ));
                }
            }
            conv_norm_keys(
                &format!("{ours}.project"),
                &format!("{theirs}.{}", k + 2),
                &block.project,
                &mut out,
            );
        }
    }
    conv_norm_keys(
        "head",
        &format!("features.{}", net.stages.len() + 1),
        &net.head,
        &mut out,
    );
    out
}

fn adapt_stem(data: TensorData, to: usize) -> (TensorData, StemAdaptation) {
    let shape: Vec<usize> = data.shape().to_vec();
    let (o, from, kh, kw) = (shape[0], shape[1], shape[2], shape[3]);
    let v: Vec<f32> = data
        .convert::<f32>()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    let k = kh * kw;
    let mut out = vec![0.0f32; o * to * k];
    let how = if to == 1 {
        for oc in 0..o {
            for ic in 0..from {
                for p in 0..k {
                    out[oc * k + p] += v[(oc * from + ic) * k + p] / from as f32;
                }
            }
        }
        StemAdaptation::Averaged { from }
    } else {
        let scale = from as f32 / to as f32;
        for oc in 0..o {
            for ic in 0..to {
                for p in 0..k {
                    out[(oc * to + ic) * k + p] = v[(oc * from + ic % from) * k + p] * scale;
                }
            }
        }
        StemAdaptation::Repeated { from, to, scale }
    };
    (TensorData::new(out, [o, to, kh, kw]), how)
}

/// Loads a torchvision `efficientnet_b0` state dict (a PyTorch `.pth`/`.pt` file, or
/// `.safetensors`, chosen by extension) into `net`, which must use BatchNorm. The width and
/// depth multipliers must match the file (B0 weights need 1.0 / 1.0); the input channel
/// count may differ (see the module docs).
pub fn load_torchvision(net: &mut EfficientNet, path: impl AsRef<Path>) -> Result<LoadReport> {
    let path = path.as_ref();
    if let Norm::Group(_) = net.stem.norm {
        return Err(EncoderError::UnsupportedNorm("GroupNorm".into()));
    }
    let file_err = |message: String| EncoderError::WeightFile {
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(file_err("no such file".into()));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let file: BTreeMap<String, burn::store::burn_pack::Tensor> = if ext == "safetensors" {
        let mut store = SafetensorsStore::from_file(path);
        store
            .get_all_tensors()
            .map_err(|e| file_err(e.to_string()))?
            .clone()
    } else {
        let mut store = PytorchStore::from_file(path);
        store
            .get_all_tensors()
            .map_err(|e| file_err(e.to_string()))?
            .clone()
    };
    // The model's own tensor shapes, by burn path.
    let ours: BTreeMap<String, Vec<usize>> = net
        .collect(None, None, true)
        .into_iter()
        .map(|t| (t.name.clone(), t.shape.to_vec()))
        .collect();
    let mut tensors = Vec::new();
    let mut stem = StemAdaptation::None;
    let keys = torchvision_keys(net);
    for (burn_path, key) in &keys {
        let expected = ours.get(burn_path).cloned().unwrap_or_default();
        let src = file
            .get(key)
            .ok_or_else(|| EncoderError::MissingWeight { key: key.clone() })?;
        let found: Vec<usize> = src.shape.to_vec();
        let mut data = bridge::to_data(src)
            .map_err(|e| file_err(format!("{key}: {e}")))?
            .convert::<f32>();
        if found != expected {
            let is_stem = burn_path == "stem.conv.weight";
            let adaptable = is_stem
                && found.len() == 4
                && expected.len() == 4
                && found[0] == expected[0]
                && found[2..] == expected[2..];
            if !adaptable {
                return Err(EncoderError::WeightShape {
                    key: key.clone(),
                    expected,
                    found,
                });
            }
            let (d, how) = adapt_stem(data, expected[1]);
            data = d;
            stem = how;
        }
        tensors.push(bridge::from_data(data, burn_path.clone(), None));
    }
    let result = net.apply(tensors, None, None, true);
    if let Some(e) = result.errors.first() {
        return Err(file_err(e.to_string()));
    }
    if let Some((missing, _)) = result.missing.first() {
        let key = keys
            .iter()
            .find(|(b, _)| b == missing)
            .map(|(_, k)| k.clone())
            .unwrap_or_else(|| missing.clone());
        return Err(EncoderError::MissingWeight { key });
    }
    let used: std::collections::BTreeSet<&str> = keys.iter().map(|(_, k)| k.as_str()).collect();
    let ignored = file
        .keys()
        .filter(|k| !used.contains(k.as_str()))
        .cloned()
        .collect();
    Ok(LoadReport {
        loaded: keys.len(),
        stem,
        ignored,
    })
}
