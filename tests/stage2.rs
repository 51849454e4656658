//! Stage II on a tiny policy: the frozen parts stay frozen, the critic warms up before the
//! actor moves, a resumed run continues exactly as the uninterrupted one, and bad input is
//! refused with errors that name it.

use burn::tensor::Device;
use roamflow::policy::{PolicyConfig, RoamFlowPolicy, policy_stage};
use roamflow::progress::Silent;
use roamflow::stage2::{
    CriticConfig, CriticInputs, IterationRecord, Stage2Config, Stage2Trainer, generator_response,
    read_curves, read_rollout_dumps, snapshot_path, write_curves,
};
use roamflow_world::Split;

fn tiny_policy() -> RoamFlowPolicy {
    PolicyConfig::tiny().init(&Device::flex()).unwrap()
}

fn tiny_config() -> Stage2Config {
    let mut config = Stage2Config {
        iterations: 2,
        critic_warmup_iterations: 1,
        ..Stage2Config::tiny()
    };
    // An untrained distance head puts every image near: it would Stop at once. These
    // episodes run to the step limit (the truncation path); the unit tests of
    // `episode_transitions` cover the Stop.
    config.agent.stop.stop_distance = -1.0;
    config
}

fn bytes<M: burn::module::Module>(m: &M) -> Vec<u8> {
    roamflow::checkpoint::module_bytes(m).unwrap()
}

/// The record without its wall-clock figures.
fn deterministic(r: &IterationRecord) -> IterationRecord {
    IterationRecord {
        decisions_per_s: 0.0,
        update_s: 0.0,
        ..r.clone()
    }
}

#[test]
fn stage2_trains_only_the_generator_after_the_critic_warm_up_and_resumes_exactly() {
    let dir = std::env::temp_dir().join(format!("roamflow-stage2-{}", std::process::id()));
    let train = Device::flex().autodiff();
    let start = tiny_policy();
    let (encoder0, evaluator0, generator0) = (
        bytes(&start.encoder),
        bytes(&start.evaluator),
        bytes(&start.generator),
    );
    let mut trainer = Stage2Trainer::new(tiny_config(), start, &train).unwrap();
    let first = trainer.run_iteration().unwrap();
    assert!(first.decisions >= 1 && first.episodes >= 1, "{first:?}");
    assert!(!first.actor_updated);
    assert!(
        first.value_loss.is_finite() && first.value_loss > 0.0,
        "{first:?}"
    );
    assert!((0.08..=0.14).contains(&first.sigma), "σ = {}", first.sigma);
    let explained = first.explained_variance.expect("the returns vary");
    assert!(explained.is_finite() && explained <= 1.0, "{first:?}");
    // Warm-up: only the critic moved.
    let after_warmup = trainer.policy();
    assert_eq!(bytes(&after_warmup.generator), generator0);
    trainer.save_checkpoint(dir.join("checkpoint")).unwrap();

    let second = trainer.run_iteration().unwrap();
    assert!(second.actor_updated && second.epochs >= 1, "{second:?}");
    assert!(second.policy_loss.is_finite());
    let trained = trainer.policy();
    assert_ne!(
        bytes(&trained.generator),
        generator0,
        "the actor did not move"
    );
    assert_eq!(
        bytes(&trained.encoder),
        encoder0,
        "the encoder must stay frozen"
    );
    assert_eq!(
        bytes(&trained.evaluator),
        evaluator0,
        "the evaluator must stay frozen"
    );
    assert_eq!(second.total_decisions, first.decisions + second.decisions);

    // Resumed from after the first iteration, the second is the same, also when the
    // resume asks for snapshots the run did not keep (they do not change the run).
    let with_snapshots = Stage2Config {
        snapshot_every: 1,
        ..tiny_config()
    };
    let mut resumed =
        Stage2Trainer::resume(dir.join("checkpoint"), Some(&with_snapshots), &train).unwrap();
    assert_eq!(resumed.iteration(), 1);
    let run_dir = dir.join("resumed");
    resumed.run(&run_dir, &Silent).unwrap();
    let again = resumed.history().last().unwrap();
    assert_eq!(deterministic(again), deterministic(&second));
    assert_eq!(
        bytes(&resumed.policy().generator),
        bytes(&trained.generator)
    );
    // The snapshot of iteration 2 is the run's policy there, marked Stage II; none was
    // kept for the iteration before the resume.
    let snapshot = snapshot_path(&run_dir, 2);
    assert!(snapshot.ends_with("snapshots/policy-iter-000002.rfp"));
    assert_eq!(policy_stage(&snapshot).unwrap(), 2);
    let kept = RoamFlowPolicy::load(&snapshot, &Device::flex()).unwrap();
    assert_eq!(bytes(&kept.generator), bytes(&trained.generator));
    assert!(!snapshot_path(&run_dir, 1).exists());

    // rl.csv reads back to the records.
    write_curves(trainer.history(), &dir).unwrap();
    assert!(dir.join("rewards.png").exists());
    let read = read_curves(&dir.join("rl.csv")).unwrap();
    assert_eq!(read.len(), 2);
    for (a, b) in read.iter().zip(trainer.history()) {
        assert_eq!(
            (
                a.iteration,
                a.decisions,
                a.episodes,
                &a.family,
                a.actor_updated,
                a.epochs
            ),
            (
                b.iteration,
                b.decisions,
                b.episodes,
                &b.family,
                b.actor_updated,
                b.epochs
            )
        );
    }
    assert_eq!(read, trainer.history());

    // The weights-only file is marked Stage II and loads as a policy.
    let path = dir.join("policy.rfp");
    trained.save_stage(&path, 2).unwrap();
    assert_eq!(policy_stage(&path).unwrap(), 2);
    let loaded = RoamFlowPolicy::load(&path, &Device::flex()).unwrap();
    assert_eq!(bytes(&loaded.generator), bytes(&trained.generator));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_privileged_critic_with_its_own_epochs_leaves_the_rollout_alone_and_resumes_exactly() {
    let dir = std::env::temp_dir().join(format!("roamflow-stage2-critic-{}", std::process::id()));
    let train = Device::flex().autodiff();
    let privileged = Stage2Config {
        critic: CriticConfig {
            extra_epochs: 2,
            inputs: CriticInputs::ContextAndSimulator,
            ..CriticConfig::default()
        },
        ..tiny_config()
    };
    let mut paper = Stage2Trainer::new(tiny_config(), tiny_policy(), &train).unwrap();
    let mut other = Stage2Trainer::new(privileged.clone(), tiny_policy(), &train)
        .unwrap()
        .dump_rollouts_to(dir.join("rollouts"));
    let (a, b) = (
        paper.run_iteration().unwrap(),
        other.run_iteration().unwrap(),
    );
    // The critic does not act: the same episodes, decisions and rewards.
    assert_eq!(
        (a.decisions, a.episodes, a.mean_return, a.sr, a.cr),
        (b.decisions, b.episodes, b.mean_return, b.sr, b.cr)
    );
    // It reads other inputs and trains longer, so it is another critic.
    assert!(b.value_loss.is_finite() && b.value_loss > 0.0, "{b:?}");
    assert_ne!(a.value_loss, b.value_loss);
    assert_ne!(bytes(paper.critic()), bytes(other.critic()));
    // The dump holds one row and one `C_t` per transition.
    let csv = std::fs::read_to_string(dir.join("rollouts/iter-000000.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(
        lines[0].starts_with("index,step,end,reward,"),
        "{}",
        lines[0]
    );
    assert_eq!(lines.len(), 1 + b.decisions);
    assert!(lines.last().unwrap().contains(",truncated,"), "{csv}");
    let width = PolicyConfig::tiny().encoder.d_model;
    let contexts = std::fs::metadata(dir.join("rollouts/iter-000000-context.f32")).unwrap();
    assert_eq!(contexts.len() as usize, b.decisions * width * 4);
    let dumped = read_rollout_dumps(dir.join("rollouts")).unwrap();
    assert_eq!(dumped.len(), 1);
    assert_eq!(dumped[0].family, roamflow_world::SceneFamily::Apartment);
    assert_eq!(dumped[0].transitions.len(), b.decisions);
    let episodes = dumped[0]
        .transitions
        .iter()
        .filter(|t| t.ends_episode)
        .count();
    assert_eq!(episodes, b.episodes);
    // A dump whose `C_t` file lost its tail is refused, naming the file.
    let copy = dir.join("rollouts-cut");
    std::fs::create_dir_all(&copy).unwrap();
    for name in [
        "iter-000000.csv",
        "iter-000000.json",
        "iter-000000-context.f32",
    ] {
        std::fs::copy(dir.join("rollouts").join(name), copy.join(name)).unwrap();
    }
    let cut = std::fs::OpenOptions::new()
        .write(true)
        .open(copy.join("iter-000000-context.f32"))
        .unwrap();
    cut.set_len(contexts.len() - 4).unwrap();
    let refused = read_rollout_dumps(&copy).unwrap_err().to_string();
    assert!(refused.contains("iter-000000-context.f32"), "{refused}");
    other.save_checkpoint(dir.join("checkpoint")).unwrap();
    let second = other.run_iteration().unwrap();
    assert!(second.actor_updated);
    let mut resumed =
        Stage2Trainer::resume(dir.join("checkpoint"), Some(&privileged), &train).unwrap();
    let again = resumed.run_iteration().unwrap();
    assert_eq!(deterministic(&again), deterministic(&second));
    assert_eq!(bytes(resumed.critic()), bytes(other.critic()));
    // The run's critic is not the paper's: resuming it with the paper's settings is refused.
    let err = Stage2Trainer::resume(dir.join("checkpoint"), Some(&tiny_config()), &train)
        .err()
        .expect("another critic")
        .to_string();
    assert!(err.contains("critic"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stage2_refuses_bad_input_with_errors_that_name_it() {
    let dir = std::env::temp_dir().join(format!("roamflow-stage2-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let train = Device::flex().autodiff();
    // Rollouts on val or test scenes.
    let mut config = tiny_config();
    config.episodes.split = Split::Val;
    let err = Stage2Trainer::new(config, tiny_policy(), &train)
        .err()
        .expect("val episodes are refused")
        .to_string();
    assert!(err.contains("episodes.split"), "{err}");
    // A plain device cannot train.
    let err = Stage2Trainer::new(tiny_config(), tiny_policy(), &Device::flex())
        .err()
        .expect("a plain device is refused")
        .to_string();
    assert!(err.contains("autodiff"), "{err}");
    // A baseline's network (here NoMaD's DDPM) is not MeanFlow's transport.
    let mut ddpm = PolicyConfig::tiny();
    ddpm.method = "nomad".parse().unwrap();
    let err = Stage2Trainer::new(tiny_config(), ddpm.init(&Device::flex()).unwrap(), &train)
        .err()
        .expect("a DDPM policy is refused")
        .to_string();
    assert!(err.contains("ddpm") && err.contains("mean-flow"), "{err}");
    // A Stage I policy file is not a resumable Stage II run.
    let policy_path = dir.join("policy.rfp");
    tiny_policy().save(&policy_path).unwrap();
    assert_eq!(policy_stage(&policy_path).unwrap(), 1);
    let err = Stage2Trainer::resume(&policy_path, None, &train)
        .err()
        .expect("not a Stage II checkpoint")
        .to_string();
    assert!(err.contains("not a resumable Stage II run"), "{err}");
    // A resume folder from another configuration.
    let trainer = Stage2Trainer::new(tiny_config(), tiny_policy(), &train).unwrap();
    let ckpt = dir.join("checkpoint");
    trainer.save_checkpoint(&ckpt).unwrap();
    let other = Stage2Config {
        actor_lr: 1e-3,
        ..tiny_config()
    };
    let err = Stage2Trainer::resume(&ckpt, Some(&other), &train)
        .err()
        .expect("another configuration")
        .to_string();
    assert!(err.contains("actor_lr"), "{err}");
    // A damaged checkpoint: a flipped byte in one part is an error naming that part.
    let part = ckpt.join("actor_optimizer.bin");
    let mut raw = std::fs::read(&part).unwrap();
    let n = raw.len();
    raw[n - 10] ^= 0xff;
    std::fs::write(&part, raw).unwrap();
    let err = Stage2Trainer::resume(&ckpt, None, &train)
        .err()
        .expect("a damaged part")
        .to_string();
    assert!(
        err.contains("actor_optimizer.bin") && err.contains("damaged"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_joint_tuple_ratio_is_one_at_the_sampling_parameters_and_a_joint_run_trains() {
    use roamflow::stage2::Execute;
    let train = Device::flex().autodiff();
    let mut config = Stage2Config {
        iterations: 1,
        critic_warmup_iterations: 0,
        execute: Execute::EvaluatorChoiceJoint,
        ..tiny_config()
    };
    config.agent.candidates = 3;
    config.update.epochs = 1;
    // A step too small to move the ratio: the update's log-probabilities of the stored
    // tuples must equal the rollout's (which chains are stored, and how they are averaged).
    // The tiny policy's `C_t` barely varies, so the layout of the conditions is checked by
    // roamflow-meanflow's `a_tuples_log_prob_is_the_mean_of_its_chains_...` test instead.
    let still = Stage2Config {
        actor_lr: 1e-12,
        ..config.clone()
    };
    let mut trainer = Stage2Trainer::new(still, tiny_policy(), &train).unwrap();
    let record = trainer.run_iteration().unwrap();
    assert!(record.actor_updated && record.decisions >= 1, "{record:?}");
    assert!(record.approx_kl.abs() < 1e-6, "{record:?}");
    assert_eq!(record.clip_fraction, 0.0, "{record:?}");
    // At the default rate the generator moves.
    let start = tiny_policy();
    let generator0 = bytes(&start.generator);
    let mut trainer = Stage2Trainer::new(config, start, &train).unwrap();
    let record = trainer.run_iteration().unwrap();
    assert!(record.policy_loss.is_finite(), "{record:?}");
    assert_ne!(bytes(&trainer.policy().generator), generator0);
    assert_eq!(
        "evaluator_choice_joint".parse::<Execute>().unwrap(),
        Execute::EvaluatorChoiceJoint
    );
}

#[test]
fn parallel_rollouts_are_the_same_on_one_and_two_threads() {
    let train = Device::flex().autodiff();
    let config = Stage2Config {
        iterations: 1,
        critic_warmup_iterations: 0,
        parallel_envs: 3,
        ..tiny_config()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut trainer = Stage2Trainer::new(config.clone(), tiny_policy(), &train).unwrap();
            let record = trainer.run_iteration().unwrap();
            (
                deterministic(&record),
                generator_response(&trainer.policy()).unwrap(),
            )
        })
    };
    let (one, weights_one) = run(1);
    let (two, weights_two) = run(2);
    assert!(one.episodes >= 3, "{one:?}");
    assert_eq!(one, two);
    assert!(
        weights_one == weights_two,
        "the updates differ with the thread count"
    );
}

#[test]
fn navigate_runs_the_sampled_transport_of_a_run_or_a_fresh_head_and_refuses_a_foreign_run() {
    use roamflow::navigation::{
        BenchmarkConfig, CustomProposer, GraphKind, LearnedConfig, Method, NavigateConfig,
        evaluate_with,
    };
    use roamflow::stage2::{Execute, SampledFrom, sampled_proposer};
    let dir = std::env::temp_dir().join(format!("roamflow-stage2-sampled-{}", std::process::id()));
    let train = Device::flex().autodiff();
    // A run folder as `train_rl` leaves it: `checkpoint/` and `policy.rfp`.
    let run = dir.join("run");
    let trainer = Stage2Trainer::new(tiny_config(), tiny_policy(), &train).unwrap();
    trainer.save_checkpoint(run.join("checkpoint")).unwrap();
    trainer
        .policy()
        .save_stage(run.join("policy.rfp"), 2)
        .unwrap();
    // Stage II's evaluation executes the proposer's choice: the paper's selection.
    let mut agent = LearnedConfig {
        candidates: 2,
        ..LearnedConfig::paper_selection()
    };
    agent.stop.stop_distance = -1.0;
    let config = NavigateConfig {
        checkpoint: Some(run.join("policy.rfp")),
        methods: vec![Method::Roamflow],
        benchmark: BenchmarkConfig {
            episodes: 1,
            image_size: 32,
            seed: 3,
            figures: 0,
            max_steps: 30,
            graph: GraphKind::Route,
            ..BenchmarkConfig::default()
        },
        agent,
        ..NavigateConfig::default()
    };
    let proposer = |from: SampledFrom, execute: Execute| CustomProposer {
        label_suffix: "_sampled".into(),
        make: Box::new(move |policy| Ok(Box::new(sampled_proposer(&from, policy, execute)?) as _)),
    };
    let sampled = proposer(SampledFrom::Run(run.clone()), Execute::Sampled);
    // The episodes without their wall-clock figures.
    let read = |out: &std::path::Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(out.join("episodes.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("inference_ms");
                v
            })
            .collect()
    };
    let a = dir.join("a");
    let summaries = evaluate_with(&config, &a, Some(&sampled), |_, _| {}).unwrap();
    assert_eq!(summaries[0].method, "roamflow_rl_sampled");
    assert_eq!(summaries[0].episodes, 1);
    // The same seed gives the same episode, sample for sample.
    let b = dir.join("b");
    evaluate_with(&config, &b, Some(&sampled), |_, _| {}).unwrap();
    assert_eq!(read(&a), read(&b));
    // The evaluator's choice of several chains, and a fresh head, run too.
    let choice = proposer(SampledFrom::Run(run.clone()), Execute::EvaluatorChoice);
    evaluate_with(&config, &dir.join("c"), Some(&choice), |_, _| {}).unwrap();
    let fresh = proposer(SampledFrom::Fresh, Execute::Sampled);
    evaluate_with(&config, &dir.join("d"), Some(&fresh), |_, _| {}).unwrap();
    assert_eq!(SampledFrom::parse("fresh"), SampledFrom::Fresh);

    // A checkpoint whose generator is not the run's is refused, naming the run.
    let mut other = PolicyConfig::tiny();
    other.generator.seed ^= 0x5eed;
    let foreign = dir.join("foreign.rfp");
    other.init(&Device::flex()).unwrap().save(&foreign).unwrap();
    let err = evaluate_with(
        &NavigateConfig {
            checkpoint: Some(foreign),
            ..config.clone()
        },
        &dir.join("e"),
        Some(&sampled),
        |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("not the evaluated checkpoint's") && err.contains("run"),
        "{err}"
    );
    // A folder without a run, and another method beside the proposer, are errors.
    let nowhere = proposer(SampledFrom::Run(dir.join("a")), Execute::Sampled);
    let err = evaluate_with(&config, &dir.join("f"), Some(&nowhere), |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("not a Stage II run folder"), "{err}");
    let err = evaluate_with(
        &NavigateConfig {
            methods: vec![Method::Roamflow, Method::Straight],
            ..config.clone()
        },
        &dir.join("g"),
        Some(&sampled),
        |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("`roamflow` method only"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stage2_configs_read_back_and_a_partial_agent_table_keeps_the_papers_selection() {
    let dir = std::env::temp_dir().join(format!("roamflow-stage2-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Every Stage II configuration reads back to itself (the clearance filter's `None`
    // included: a resumed run compares the two).
    for config in [Stage2Config::default(), Stage2Config::tiny(), tiny_config()] {
        let path = dir.join("config.toml");
        roamflow::config_file::save(&config, &path).unwrap();
        let back: Stage2Config = roamflow::config_file::load(&path).unwrap();
        assert_eq!(back, config);
    }
    // A file that sets one field of the agent gets the paper's selection for the rest,
    // not the navigation default, and validates.
    let path = dir.join("partial.toml");
    std::fs::write(&path, "[agent.stop]\nalign_before_stop = false\n").unwrap();
    let partial: Stage2Config = roamflow::config_file::load(&path).unwrap();
    assert!(!partial.agent.stop.align_before_stop);
    let paper = roamflow::navigation::LearnedConfig::paper_selection();
    assert_eq!(partial.agent.selection, paper.selection);
    assert_eq!(partial.agent.consensus_clearance_m, None);
    partial.validate().unwrap();
    // Asking for another selection is still refused, with the reason.
    std::fs::write(&path, "[agent]\nselection = \"consensus\"\n").unwrap();
    let consensus: Stage2Config = roamflow::config_file::load(&path).unwrap();
    let err = consensus.validate().unwrap_err().to_string();
    assert!(err.contains("evaluator"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_critic_that_sees_the_steps_left_can_end_episodes_at_the_limit_without_a_bootstrap() {
    let dir = std::env::temp_dir().join(format!("roamflow-stage2-limit-{}", std::process::id()));
    let train = Device::flex().autodiff();
    let config = |limit_ends_episode| Stage2Config {
        critic: CriticConfig {
            inputs: CriticInputs::Simulator,
            limit_ends_episode,
            ..CriticConfig::default()
        },
        // Raw rewards, so that a final transition's return can be read off its terms.
        reward_scale: false,
        ..tiny_config()
    };
    // The last transition of each episode (every one here ends at the step limit): its
    // GAE return is its own reward when the limit ends the episode, and the reward plus
    // the discounted bootstrap value otherwise.
    let final_gaps = |limit_ends_episode: bool| -> Vec<f32> {
        let out = dir.join(format!("{limit_ends_episode}"));
        let mut trainer = Stage2Trainer::new(config(limit_ends_episode), tiny_policy(), &train)
            .unwrap()
            .dump_rollouts_to(out.clone());
        trainer.run_iteration().unwrap();
        let dumped = read_rollout_dumps(&out).unwrap();
        dumped[0]
            .transitions
            .iter()
            .filter(|t| t.ends_episode)
            .map(|t| (t.ret - t.terms.total()).abs())
            .collect()
    };
    let ended = final_gaps(true);
    assert!(!ended.is_empty());
    assert!(ended.iter().all(|&gap| gap < 1e-5), "{ended:?}");
    let bootstrapped = final_gaps(false);
    assert_eq!(bootstrapped.len(), ended.len());
    assert!(
        bootstrapped.iter().any(|&gap| gap > 1e-4),
        "{bootstrapped:?}"
    );
    // A critic on C_t alone cannot see the limit: the option is refused, naming itself.
    let blind = Stage2Config {
        critic: CriticConfig {
            limit_ends_episode: true,
            ..CriticConfig::default()
        },
        ..tiny_config()
    };
    let refused = blind.validate().unwrap_err().to_string();
    assert!(refused.contains("critic.limit_ends_episode"), "{refused}");
    std::fs::remove_dir_all(&dir).ok();
}
