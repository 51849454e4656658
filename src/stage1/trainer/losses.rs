//! The losses of one batch: MeanFlow imitation, the distance and goal pose heads, and the
//! evaluator's regression on proposals (or NavDP's critic pairs).

use burn::module::Module;
use burn::tensor::{Int, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use roamflow_baselines::{AnyGenerator, Generator};
use roamflow_evaluator::{navdp_labels, rotate_about_start, target_scores};
use roamflow_meanflow::Objective;
use roamflow_world::{DistanceField, Vec2, World};

use super::shards::{BatchShare, EncoderTurn, share};
use crate::actions::to_world_frame;
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::policy::{GeneratorMethod, NavDpConfig, RoamFlowPolicy, to_vec};
use crate::stage1::config::Stage1Config;
use crate::stage1::metrics::RobotFrameClearance;
use crate::stage1::samples::{BatchImages, Sample};

impl Losses {
    /// The MeanFlow loss and MSE, zeros for a batch without imitated goals.
    pub(super) fn meanflow_terms(&self) -> (Tensor<1>, Tensor<1>) {
        match &self.meanflow {
            Some(m) => (m.loss.clone(), m.mse.clone()),
            None => {
                let zero = self.distance.zeros_like().detach();
                (zero.clone(), zero)
            }
        }
    }
}

pub(super) struct Losses {
    pub(super) total: Tensor<1>,
    /// `None` when no sample of the batch has an imitated goal.
    pub(super) meanflow: Option<roamflow_meanflow::MeanFlowLoss>,
    pub(super) distance: Tensor<1>,
    pub(super) evaluator: Tensor<1>,
    pub(super) evaluator_ranking: Tensor<1>,
    pub(super) goal_pose: Tensor<1>,
    pub(super) target_mean: f64,
}

/// A batch (or a shard of one): its samples and images, and the dataset and distance
/// fields they come from.
#[derive(Clone, Copy)]
pub(super) struct BatchRef<'b> {
    pub(super) dataset: &'b Dataset,
    pub(super) fields: &'b [DistanceField],
    /// The dataset's scenes, for the evaluator's goal-progress term.
    pub(super) worlds: &'b [World],
    pub(super) samples: &'b [Sample],
    pub(super) images: &'b BatchImages,
}

/// What the losses of a batch need from the trainer (borrowed by every shard's thread).
#[derive(Clone, Copy)]
pub(super) struct LossContext<'c> {
    pub(super) config: &'c Stage1Config,
    pub(super) objective: &'c AnyGenerator,
}

impl LossContext<'_> {
    /// The losses of `batch`, each term a mean over its samples scaled by `share_of` (the
    /// samples' part of the whole batch's; all ones for a whole batch). `turn` orders the
    /// Transformer's pass among concurrent shards.
    pub(super) fn losses(
        &self,
        policy: &RoamFlowPolicy,
        batch: BatchRef<'_>,
        rng: &mut ChaCha8Rng,
        share_of: &BatchShare,
        turn: Option<&EncoderTurn>,
    ) -> Result<Losses> {
        let BatchRef {
            dataset,
            fields,
            worlds,
            samples,
            images,
        } = batch;
        let device = policy.device();
        let fractions = share_of.fractions(samples);
        let b = samples.len();
        let t = self.config.policy.actions.horizon;
        let (observations, goals) = images.views();
        let evaluator_only = self.config.evaluator_only;
        let context = if evaluator_only {
            // The frozen encoder in inference mode (BatchNorm running statistics, as at
            // deployment), lifted back to the autodiff device for the evaluator's graph.
            let plain = device.clone().inner();
            let input = policy.encoder_input(&observations, &goals, &plain)?;
            let context = policy.encoder.clone().valid().forward(&input)?.context;
            if device.is_autodiff() {
                context.autodiff()
            } else {
                context
            }
        } else {
            let mut input = policy.encoder_input(&observations, &goals, &device)?;
            match turn {
                None => policy.encoder.forward(&input)?.context,
                Some(turn) => {
                    // The backbones' stochastic depth from the shard's own seed, the
                    // Transformer's dropout from the device's generator in turn.
                    input.drop_path_seed = Some(turn.drop_path_seed);
                    let tokens = policy.encoder.tokens(&input)?;
                    turn.begin(&device);
                    let context = policy.encoder.fuse(tokens).context;
                    turn.end();
                    context
                }
            }
        };

        // Imitation only where the expert's waypoints lead to the goal.
        let imitated: Vec<usize> = (0..b).filter(|&k| samples[k].kind.imitated()).collect();
        let meanflow = if imitated.is_empty() || evaluator_only {
            None
        } else {
            let expert: Vec<f32> = imitated
                .iter()
                .flat_map(|&k| samples[k].normalized.iter().copied())
                .collect();
            let m = imitated.len();
            let dims = self.config.policy.actions.dims();
            let x = Tensor::<3>::from_data(TensorData::new(expert, [m, t, dims]), &device);
            let rows: Vec<i64> = imitated.iter().map(|&k| k as i64).collect();
            let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [m]), &device);
            let cond = if m == b {
                context.clone()
            } else {
                context.clone().select(0, rows)
            };
            Some(self.objective.loss(&policy.generator, x, cond, rng)?)
        };

        let distance_target: Vec<f32> = samples.iter().map(|s| s.distance).collect();
        let distance_target =
            Tensor::<1>::from_data(TensorData::new(distance_target, [b]), &device);
        let distance = if evaluator_only {
            Tensor::<1>::zeros([1], &device)
        } else {
            (policy.encoder.distance(context.clone())? - distance_target)
                .powi_scalar(2)
                .mean()
        };

        // The auxiliary relative goal pose, where the goal is in the observation's scene.
        let posed: Vec<usize> = (0..b).filter(|&k| samples[k].goal_pose.is_some()).collect();
        let goal_pose = if evaluator_only || self.config.goal_pose_weight == 0.0 || posed.is_empty()
        {
            Tensor::<1>::zeros([1], &device)
        } else {
            let m = posed.len();
            let target: Vec<f32> = posed
                .iter()
                .flat_map(|&k| samples[k].goal_pose.expect("filtered"))
                .collect();
            let target = Tensor::<2>::from_data(TensorData::new(target, [m, 4]), &device);
            let rows: Vec<i64> = posed.iter().map(|&k| k as i64).collect();
            let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [m]), &device);
            let predicted = policy.encoder.goal_pose(context.clone().select(0, rows))?;
            (predicted - target).powi_scalar(2).mean()
        };

        let (evaluator, target_mean) = match &self.config.policy.method {
            GeneratorMethod::NavDp(navdp) => {
                let (trajectories, targets, mean) =
                    navdp_critic_targets(navdp, dataset, fields, samples, t, rng)?;
                let trajectories =
                    Tensor::<4>::from_data(TensorData::new(trajectories, [b, 2, t, 2]), &device);
                let targets = Tensor::<2>::from_data(TensorData::new(targets, [b, 2]), &device);
                let condition =
                    policy.evaluator_condition(context.clone().detach(), &observations)?;
                let mut terms = policy
                    .evaluator
                    .loss_terms(condition, trajectories, targets)?;
                // NavDP's critic loss is the MSE alone.
                terms.ranking = terms.ranking.mul_scalar(0.0);
                (terms, mean)
            }
            _ => {
                // Proposals from the current generator, without a graph (MeanFlow: one
                // step; a baseline: its own sampler).
                let n = self.config.train_candidates;
                let plain_context = context.clone().detach().inner();
                let generator = policy.generator.clone().valid();
                let proposals = self.objective.generate(&generator, plain_context, n, rng)?;
                let metres = to_vec(self.config.policy.actions.decode_tensor(proposals))?;
                let mut targets = Vec::with_capacity(b * n);
                for (k, s) in samples.iter().enumerate() {
                    let scene = dataset.trajectories[s.index.trajectory].scene;
                    let clearance = RobotFrameClearance {
                        field: &fields[scene],
                        pose: s.pose,
                    };
                    let chunk = &metres[k * n * t * 2..(k + 1) * n * t * 2];
                    let progress = goal_progress(
                        self.config.evaluator_progress_weight,
                        dataset,
                        worlds,
                        s,
                        chunk,
                        t,
                    )?;
                    targets.extend(
                        target_scores(chunk, t, &clearance, &self.config.target)?
                            .into_iter()
                            .zip(progress)
                            .map(|(v, p)| (v + p).max(self.config.target_floor)),
                    );
                }
                let target_mean =
                    targets.iter().map(|&v| v as f64).sum::<f64>() / targets.len() as f64;
                let trajectories =
                    Tensor::<4>::from_data(TensorData::new(metres, [b, n, t, 2]), &device);
                let targets = Tensor::<2>::from_data(TensorData::new(targets, [b, n]), &device);
                let condition =
                    policy.evaluator_condition(context.clone().detach(), &observations)?;
                let terms = policy
                    .evaluator
                    .loss_terms(condition, trajectories, targets)?;
                (terms, target_mean)
            }
        };

        // Each term is a mean over its own samples; scaled by the shard's part of the
        // batch, the shards' sums are the whole batch's means.
        let distance = share(distance, fractions.samples);
        let goal_pose = share(goal_pose, fractions.posed);
        let evaluator_mse = share(evaluator.mse, fractions.samples);
        let evaluator_ranking = share(evaluator.ranking, fractions.samples);
        let meanflow = meanflow.map(|m| roamflow_meanflow::MeanFlowLoss {
            loss: share(m.loss, fractions.imitated),
            mse: share(m.mse, fractions.imitated),
            ..m
        });
        let mut total = distance.clone().mul_scalar(self.config.distance_weight)
            + goal_pose.clone().mul_scalar(self.config.goal_pose_weight)
            + evaluator_mse
                .clone()
                .mul_scalar(self.config.evaluator_weight)
            + evaluator_ranking
                .clone()
                .mul_scalar(self.config.evaluator_ranking_weight);
        if let Some(m) = &meanflow {
            total = total + m.loss.clone();
        }
        Ok(Losses {
            total,
            meanflow,
            distance,
            evaluator: evaluator_mse,
            evaluator_ranking,
            goal_pose,
            target_mean: target_mean * fractions.samples as f64,
        })
    }
}

/// NavDP's critic data for a batch: per sample the expert's trajectory and its negative
/// (rotated about the start by a yaw within [`NavDpConfig::negative_max_yaw_deg`]), in
/// metres, with NavDP's labels from the scene's distance field; and the mean label.
fn navdp_critic_targets(
    config: &NavDpConfig,
    dataset: &Dataset,
    fields: &[DistanceField],
    samples: &[Sample],
    horizon: usize,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<f32>, Vec<f32>, f64)> {
    let max_yaw = config.negative_max_yaw_deg.to_radians();
    let mut trajectories = Vec::with_capacity(samples.len() * 2 * horizon * 2);
    let mut labels = Vec::with_capacity(samples.len() * 2);
    for s in samples {
        let yaw = if max_yaw > 0.0 {
            rng.random_range(-max_yaw..=max_yaw)
        } else {
            0.0
        };
        let negative = rotate_about_start(&s.waypoints, yaw);
        let pair: Vec<f32> = s
            .waypoints
            .iter()
            .chain(&negative)
            .flat_map(|p| [p[0], p[1]])
            .collect();
        let scene = dataset.trajectories[s.index.trajectory].scene;
        let clearance = RobotFrameClearance {
            field: &fields[scene],
            pose: s.pose,
        };
        labels.extend(navdp_labels(&pair, horizon, &clearance, &config.labels)?);
        trajectories.extend(pair);
    }
    let mean = labels.iter().map(|&v| v as f64).sum::<f64>() / labels.len().max(1) as f64;
    Ok((trajectories, labels, mean))
}

/// The evaluator's goal-progress term for the `n` candidates of one sample (`metres`: their
/// waypoints, `t` per candidate, in the sample's robot frame): `weight` times the decrease
/// of the geodesic distance to the goal's position from the robot to each candidate's last
/// waypoint ([`Stage1Config::evaluator_progress_weight`], not in the paper). Zeros where the
/// weight is 0, the goal is in another scene, or a point is off the navigable area (a
/// candidate ending in an obstacle's margin is the barrier's to score).
///
/// [`Stage1Config::evaluator_progress_weight`]: crate::stage1::Stage1Config::evaluator_progress_weight
pub(super) fn goal_progress(
    weight: f32,
    dataset: &Dataset,
    worlds: &[World],
    sample: &Sample,
    metres: &[f32],
    t: usize,
) -> Result<Vec<f32>> {
    let n = metres.len() / (t * 2);
    let scene = dataset.trajectories[sample.index.trajectory].scene;
    let goal_trajectory = &dataset.trajectories[sample.goal_trajectory];
    if weight == 0.0 || goal_trajectory.scene != scene {
        return Ok(vec![0.0; n]);
    }
    let world = worlds.get(scene).ok_or_else(|| Error::Input {
        what: "evaluator progress",
        reason: format!("no world for scene {scene} ({} given)", worlds.len()),
    })?;
    let goal = goal_trajectory.poses[sample.goal_frame].position();
    let Some(before) = world.geodesic_distance(sample.pose.position(), goal) else {
        return Ok(vec![0.0; n]);
    };
    Ok(metres
        .chunks(t * 2)
        .map(|c| {
            let end = to_world_frame(sample.pose, [c[2 * t - 2], c[2 * t - 1]]);
            world
                .geodesic_distance(Vec2::new(end[0], end[1]), goal)
                .map_or(0.0, |after| weight * (before - after))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use roamflow_world::{CameraConfig, Split};

    use super::*;
    use crate::dataset::{CollectConfig, collect};
    use crate::progress::Silent;
    use crate::stage1::samples::{GoalKind, SampleIndex};
    use crate::stage1::trainer::scene_worlds;

    fn sample(
        trajectory: usize,
        frame: usize,
        goal_trajectory: usize,
        goal_frame: usize,
        data: &Dataset,
    ) -> Sample {
        Sample {
            index: SampleIndex { trajectory, frame },
            goal_trajectory,
            goal_frame,
            kind: GoalKind::Ahead,
            pose: data.trajectories[trajectory].poses[frame],
            waypoints: Vec::new(),
            normalized: Vec::new(),
            distance: 0.0,
            strides_ahead: None,
            goal_pose: None,
        }
    }

    #[test]
    fn goal_progress_scores_the_way_to_the_goal_and_nothing_for_another_scene() {
        let dir = std::env::temp_dir().join(format!("roamflow-progress-{}", std::process::id()));
        let config = CollectConfig {
            split: Split::Train,
            episodes: 4,
            episodes_per_scene: 2,
            seed: 11,
            camera: CameraConfig {
                width: 16,
                height: 16,
                ..CameraConfig::default()
            },
            ..CollectConfig::default()
        };
        collect(&config, &dir, &Silent).unwrap();
        let data = Dataset::load(&dir).unwrap();
        let worlds = scene_worlds(&data).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let t = 8;
        // The robot's own path 8 strides of 5 steps on, toward the trajectory's final frame.
        let traj = &data.trajectories[0];
        let last = traj.poses.len() - 1;
        let s = sample(0, 0, 0, last, &data);
        let ahead: Vec<f32> = (1..=t)
            .flat_map(|k| crate::actions::to_robot_frame(s.pose, traj.poses[(5 * k).min(last)]))
            .collect();
        let stay = vec![0.0f32; 2 * t];
        let both: Vec<f32> = ahead.iter().chain(&stay).copied().collect();
        let p1 = goal_progress(1.0, &data, &worlds, &s, &both, t).unwrap();
        assert_eq!(p1.len(), 2);
        assert!(p1[0] > 0.3, "the expert's path gains on its goal: {p1:?}");
        assert!(p1[1].abs() < 1e-3, "standing still gains nothing: {p1:?}");
        let p2 = goal_progress(2.0, &data, &worlds, &s, &both, t).unwrap();
        assert!((p2[0] - 2.0 * p1[0]).abs() < 1e-4);
        assert_eq!(
            goal_progress(0.0, &data, &worlds, &s, &both, t).unwrap(),
            vec![0.0; 2]
        );
        // A goal of another scene scores nothing.
        let other = (0..data.trajectories.len())
            .find(|&k| data.trajectories[k].scene != traj.scene)
            .expect("two scenes");
        let s = sample(0, 0, other, 0, &data);
        assert_eq!(
            goal_progress(1.0, &data, &worlds, &s, &both, t).unwrap(),
            vec![0.0; 2]
        );
        // A world missing for the sample's scene is an error, not a panic.
        let scene = worlds.len() - 1;
        let k = (0..data.trajectories.len())
            .find(|&k| data.trajectories[k].scene == scene)
            .unwrap();
        let s = sample(k, 0, k, 1, &data);
        assert!(goal_progress(1.0, &data, &worlds[..scene], &s, &both, t).is_err());
    }
}
