//! The [`ObservationEncoder`]: its input checks and the forward passes, backbones to
//! tokens to `C_t` (a batch, or one frame against many goals).

use burn::module::Module;
use burn::nn::transformer::TransformerEncoderInput;
use burn::tensor::{Bool, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::config::EncoderConfig;
use super::heads::FusionHead;
use super::inference::FoldedBackbones;
use super::io::{EncoderInput, EncoderOutput, Frame, FusionTokens};
use super::positions::sinusoidal_positions;
use crate::efficientnet::EfficientNet;
use crate::error::{EncoderError, Result, shape_err};
use crate::folded::FoldedEfficientNet;

/// RGB, depth and observation+goal EfficientNets with the fusion Transformer.
#[derive(Module, Debug)]
pub struct ObservationEncoder {
    /// RGB backbone (3 channels).
    pub rgb: EfficientNet,
    /// Depth backbone (1 channel; `None` without depth, [`EncoderConfig::depth`]).
    pub depth: Option<EfficientNet>,
    /// Observation + goal backbone (6 channels).
    pub goal: EfficientNet,
    /// Projections, Transformer, distance head.
    pub head: FusionHead,
    /// The configuration it was built from.
    #[module(skip)]
    pub config: EncoderConfig,
}

fn check_image(what: &str, t: &Tensor<4>, b: usize, c: usize, hw: [usize; 2]) -> Result<()> {
    let dims = t.dims();
    if dims != [b, c, hw[0], hw[1]] {
        return Err(shape_err(
            what,
            format!("{:?}", [b, c, hw[0], hw[1]]),
            format!("{dims:?}"),
        ));
    }
    Ok(())
}

fn check_finite(what: &str, t: &Tensor<4>) -> Result<()> {
    let bad = t.clone().is_nan().any().into_scalar::<bool>()
        || t.clone().abs().max().into_scalar::<f32>().is_infinite();
    if bad {
        return Err(EncoderError::NonFinite {
            what: what.to_string(),
        });
    }
    Ok(())
}

impl ObservationEncoder {
    /// Checks the input: every image `[B, C, H, W]` with the configured size, the right
    /// channel counts, one batch size, finite values, `context_frames` past frames.
    pub fn validate(&self, input: &EncoderInput) -> Result<()> {
        let hw = self.config.image_size;
        let b = input.current.rgb.dims()[0];
        if b == 0 {
            return Err(shape_err("batch", "at least one sample", "0"));
        }
        if input.past.len() != self.config.context_frames {
            return Err(shape_err(
                "past frames",
                self.config.context_frames.to_string(),
                input.past.len().to_string(),
            ));
        }
        let mut images = vec![
            ("current RGB", &input.current.rgb, 3),
            ("current depth", &input.current.depth, 1),
            ("goal RGB", &input.goal, 3),
        ];
        for f in &input.past {
            images.push(("past RGB", &f.rgb, 3));
            images.push(("past depth", &f.depth, 1));
        }
        for (what, t, c) in images {
            check_image(what, t, b, c, hw)?;
            check_finite(what, t)?;
        }
        if let Some(mask) = &input.goal_mask
            && mask.len() != b
        {
            return Err(shape_err(
                "goal mask",
                b.to_string(),
                mask.len().to_string(),
            ));
        }
        Ok(())
    }

    /// Encodes a batch: `C_t` and the output tokens.
    pub fn forward(&self, input: &EncoderInput) -> Result<EncoderOutput> {
        self.forward_with(input, None)
    }

    pub(super) fn forward_with(
        &self,
        input: &EncoderInput,
        folded: Option<&FoldedBackbones>,
    ) -> Result<EncoderOutput> {
        let tokens = self.tokens_with(input, folded)?;
        Ok(self.fuse(tokens))
    }

    /// The first half of [`forward`](Self::forward): the backbones and the projections, up
    /// to the Transformer's input tokens. With [`fuse`](Self::fuse) it is `forward`, split
    /// where the training randomness changes hands: the backbones' stochastic depth can draw
    /// from [`EncoderInput::drop_path_seed`], the Transformer's dropout only from the
    /// device's generator.
    pub fn tokens(&self, input: &EncoderInput) -> Result<FusionTokens> {
        self.tokens_with(input, None)
    }

    fn tokens_with(
        &self,
        input: &EncoderInput,
        folded: Option<&FoldedBackbones>,
    ) -> Result<FusionTokens> {
        self.validate(input)?;
        let device = input.current.rgb.device();
        let b = input.current.rgb.dims()[0];
        let n_obs = input.past.len() + 1;
        // All observation frames through the RGB and depth backbones in one batch each.
        let frames: Vec<&Frame> = input
            .past
            .iter()
            .chain(std::iter::once(&input.current))
            .collect();
        let rgb = Tensor::cat(frames.iter().map(|f| f.rgb.clone()).collect(), 0);
        let depth = Tensor::cat(frames.iter().map(|f| f.depth.clone()).collect(), 0);
        let stacked = Tensor::cat(vec![input.current.rgb.clone(), input.goal.clone()], 1);
        let (rgb_f, depth_f, goal_f) =
            self.backbone_features(rgb, depth, stacked, folded, input.drop_path_seed)?;
        let obs = self
            .head
            .obs_proj
            .forward(observation_features(rgb_f, depth_f)); // [n_obs * B, d]
        let d = self.config.d_model;
        let obs = obs.reshape([n_obs, b, d]).swap_dims(0, 1); // [B, n_obs, d]
        let goal = self.head.goal_proj.forward(goal_f).reshape([b, 1, d]);
        let n = n_obs + 1;
        let tokens =
            Tensor::cat(vec![obs, goal], 1) + sinusoidal_positions(n, d, &device).unsqueeze::<3>();
        let goal_mask = input.goal_mask.clone().filter(|m| m.iter().any(|&x| x));
        Ok(FusionTokens { tokens, goal_mask })
    }

    /// The second half of [`forward`](Self::forward): the Transformer and the pooling into
    /// `C_t` (see [`tokens`](Self::tokens)).
    pub fn fuse(&self, input: FusionTokens) -> EncoderOutput {
        let FusionTokens { tokens, goal_mask } = input;
        let [b, n, d] = tokens.dims();
        let device = tokens.device();
        let mut tin = TransformerEncoderInput::new(tokens);
        if let Some(mask) = &goal_mask {
            let pad: Vec<bool> = mask
                .iter()
                .flat_map(|&m| (0..n).map(move |i| m && i == n - 1))
                .collect();
            tin = tin.mask_pad(Tensor::<2, Bool>::from_data(
                TensorData::new(pad, [b, n]),
                &device,
            ));
        }
        let out = self.head.transformer.forward(tin);
        let context = match &goal_mask {
            None => out.clone().mean_dim(1).reshape([b, d]),
            Some(mask) => {
                // Zero the goal token where masked and rescale by n / (n - 1).
                let w: Vec<f32> = mask
                    .iter()
                    .flat_map(|&m| {
                        (0..n).map(move |i| {
                            if !m {
                                1.0
                            } else if i == n - 1 {
                                0.0
                            } else {
                                n as f32 / (n - 1) as f32
                            }
                        })
                    })
                    .collect();
                let w = Tensor::<3>::from_data(TensorData::new(w, [b, n, 1]), &device);
                (out.clone() * w).mean_dim(1).reshape([b, d])
            }
        };
        EncoderOutput {
            context,
            tokens: out,
        }
    }

    /// The contexts of one current frame (`rgb [1, 3, H, W]`, `depth [1, 1, H, W]`, no past
    /// frames) against `G` goal images `[G, 3, H, W]`: the same numbers as
    /// [`forward`](Self::forward) on the frame repeated `G` times, but the RGB and depth
    /// backbones run once instead of `G` times (what localizing one observation against
    /// many graph nodes needs).
    pub fn forward_one_to_many(&self, current: &Frame, goals: Tensor<4>) -> Result<EncoderOutput> {
        self.forward_one_to_many_with(current, goals, None)
    }

    pub(super) fn forward_one_to_many_with(
        &self,
        current: &Frame,
        goals: Tensor<4>,
        folded: Option<&FoldedBackbones>,
    ) -> Result<EncoderOutput> {
        let g = goals.dims()[0];
        if self.config.context_frames != 0 {
            return Err(EncoderError::InvalidConfig(
                "forward_one_to_many needs context_frames = 0".into(),
            ));
        }
        let hw = self.config.image_size;
        check_image("current RGB", &current.rgb, 1, 3, hw)?;
        check_image("current depth", &current.depth, 1, 1, hw)?;
        check_image("goal images", &goals, g.max(1), 3, hw)?;
        check_finite("current RGB", &current.rgb)?;
        check_finite("current depth", &current.depth)?;
        check_finite("goal images", &goals)?;
        let device = current.rgb.device();
        let d = self.config.d_model;
        let stacked = Tensor::cat(vec![current.rgb.clone().repeat_dim(0, g), goals], 1);
        let (rgb_f, depth_f, goal_f) = self.backbone_features(
            current.rgb.clone(),
            current.depth.clone(),
            stacked,
            folded,
            None,
        )?;
        let obs = self
            .head
            .obs_proj
            .forward(observation_features(rgb_f, depth_f))
            .reshape([1, 1, d])
            .repeat_dim(0, g);
        let goal = self.head.goal_proj.forward(goal_f).reshape([g, 1, d]);
        let tokens =
            Tensor::cat(vec![obs, goal], 1) + sinusoidal_positions(2, d, &device).unsqueeze::<3>();
        let out = self
            .head
            .transformer
            .forward(TransformerEncoderInput::new(tokens));
        Ok(EncoderOutput {
            context: out.clone().mean_dim(1).reshape([g, d]),
            tokens: out,
        })
    }

    /// The pooled features of the RGB, depth (when the encoder has one) and goal
    /// (6-channel) backbones: through burn's ops, or through `folded` copies, all at once
    /// on rayon's threads.
    #[allow(clippy::type_complexity)]
    fn backbone_features(
        &self,
        rgb: Tensor<4>,
        depth: Tensor<4>,
        stacked: Tensor<4>,
        folded: Option<&FoldedBackbones>,
        drop_path_seed: Option<u64>,
    ) -> Result<(Tensor<2>, Option<Tensor<2>>, Tensor<2>)> {
        let Some(f) = folded else {
            // One ChaCha stream per backbone when seeded.
            let mut streams = drop_path_seed.map(|seed| {
                [0, 1, 2].map(|stream| {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    rng.set_stream(stream);
                    rng
                })
            });
            let [s_rgb, s_depth, s_goal] = match streams.as_mut() {
                Some([a, b, c]) => [Some(a), Some(b), Some(c)],
                None => [None, None, None],
            };
            return Ok((
                self.rgb.forward_drop_seeded(rgb, s_rgb),
                self.depth
                    .as_ref()
                    .map(|net| net.forward_drop_seeded(depth, s_depth)),
                self.goal.forward_drop_seeded(stacked, s_goal),
            ));
        };
        let device = rgb.device();
        let host = |t: Tensor<4>| {
            let dims = t.dims();
            let v = t.into_data().convert::<f32>().try_into_vec::<f32>();
            (v.unwrap_or_default(), dims)
        };
        let run = |net: &FoldedEfficientNet, (v, [b, _, h, w]): (Vec<f32>, [usize; 4])| {
            net.forward(&v, b, h, w)
                .map(|out| (out, b, net.feature_dim()))
        };
        let x_depth = f.depth.as_ref().map(|_| host(depth));
        let (x_rgb, x_goal) = (host(rgb), host(stacked));
        let (r, (d, g)) = rayon::join(
            || run(&f.rgb, x_rgb),
            || {
                rayon::join(
                    || f.depth.as_ref().zip(x_depth).map(|(net, x)| run(net, x)),
                    || run(&f.goal, x_goal),
                )
            },
        );
        let tensor = |(out, b, n): (Vec<f32>, usize, usize)| {
            Tensor::<2>::from_data(TensorData::new(out, [b, n]), &device)
        };
        Ok((tensor(r?), d.transpose()?.map(tensor), tensor(g?)))
    }
}

/// The observation token's input: the RGB features, followed by the depth features where
/// the encoder has a depth backbone.
fn observation_features(rgb: Tensor<2>, depth: Option<Tensor<2>>) -> Tensor<2> {
    match depth {
        Some(depth) => Tensor::cat(vec![rgb, depth], 1),
        None => rgb,
    }
}
