//! [`Benchmark`]: running agents through the episodes at 10 Hz, scene by scene, with the
//! robot's path traced step by step.

use std::path::Path;

use roamflow_world::{Pose2, World};

use super::config::BenchmarkConfig;
use super::scenes::{PreparedEpisode, PreparedScene};
use crate::error::{Error, Result};
use crate::navigation::agent::{Command, PrivilegedAgent, Task};
use crate::navigation::episode::EpisodeResult;
use crate::navigation::figure::draw_episode;
use crate::navigation::sensors::{Sensors, Truth};

/// The benchmark: a configuration and the episodes it defines (see the [module](super)
/// docs).
pub struct Benchmark {
    /// Settings.
    pub config: BenchmarkConfig,
}

impl Benchmark {
    /// A benchmark of these settings (checked).
    pub fn new(config: BenchmarkConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// Runs every agent on every episode, streaming the scenes: each scene is built, all
    /// agents run its episodes, and it is dropped. Returns one list of results per agent,
    /// in episode order; `progress` is called after each episode with the agent's index.
    /// `figures` (if given) receives top-down pictures of the first
    /// [`BenchmarkConfig::figures`] episodes.
    pub fn run(
        &self,
        agents: &mut [&mut dyn PrivilegedAgent],
        figures: Option<&Path>,
        mut progress: impl FnMut(usize, &EpisodeResult),
    ) -> Result<Vec<Vec<EpisodeResult>>> {
        let mut out: Vec<Vec<EpisodeResult>> = agents.iter().map(|_| Vec::new()).collect();
        for scene in self.scenes() {
            let scene = scene?;
            self.run_scene(&scene, agents, figures, &mut progress, &mut out)?;
        }
        Ok(out)
    }

    /// [`Benchmark::run`] on scenes prepared up front.
    pub fn run_scenes(
        &self,
        scenes: &[PreparedScene],
        agents: &mut [&mut dyn PrivilegedAgent],
        figures: Option<&Path>,
        mut progress: impl FnMut(usize, &EpisodeResult),
    ) -> Result<Vec<Vec<EpisodeResult>>> {
        let mut out: Vec<Vec<EpisodeResult>> = agents.iter().map(|_| Vec::new()).collect();
        for scene in scenes {
            self.run_scene(scene, agents, figures, &mut progress, &mut out)?;
        }
        Ok(out)
    }

    fn run_scene(
        &self,
        scene: &PreparedScene,
        agents: &mut [&mut dyn PrivilegedAgent],
        figures: Option<&Path>,
        progress: &mut impl FnMut(usize, &EpisodeResult),
        out: &mut [Vec<EpisodeResult>],
    ) -> Result<()> {
        for (a, agent) in agents.iter_mut().enumerate() {
            for e in &scene.episodes {
                let draw = figures.filter(|_| e.index < self.config.figures);
                let r = self.run_episode(scene, e, &mut **agent, draw)?;
                progress(a, &r);
                out[a].push(r);
            }
        }
        Ok(())
    }

    /// Runs one agent on one episode and scores it.
    pub fn run_episode(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        agent: &mut dyn PrivilegedAgent,
        figures: Option<&Path>,
    ) -> Result<EpisodeResult> {
        Ok(self.run_episode_traced(scene, e, agent, figures)?.0)
    }

    /// [`run_episode`](Self::run_episode), also returning the path step by step (what
    /// Stage II computes its rewards from).
    pub fn run_episode_traced(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        agent: &mut dyn PrivilegedAgent,
        figures: Option<&Path>,
    ) -> Result<(EpisodeResult, EpisodeTrace)> {
        let c = &self.config;
        let world = &scene.world;
        let task = Task {
            goal_rgb: &e.goal_rgb,
            graph: &e.graph.graph,
            robot: *world.robot(),
            episode: e.index,
        };
        let truth = |pose: Pose2| Truth {
            world,
            graph: &e.graph,
            start: e.start,
            goal: e.goal,
            pose,
        };
        let mut trace = Trace::new(e.start);
        agent.begin_episode(&task, &truth(e.start))?;
        let mut stopped = false;
        while trace.steps < c.max_steps {
            let sensors = Sensors::new(&scene.camera, trace.pose, e.start, trace.steps);
            match agent.control(&task, &sensors, &truth(trace.pose))? {
                Command::Stop => {
                    stopped = true;
                    break;
                }
                Command::Drive { v, omega } => trace.step(world, v, omega)?,
            }
        }
        let log = agent.end_episode();
        let result = self.score(scene, e, &agent.label(), &trace, stopped, &log);
        if let Some(dir) = figures {
            std::fs::create_dir_all(dir).map_err(|err| Error::io(dir, err))?;
            let path = dir.join(format!("episode_{:03}_{}.png", e.index, result.method));
            draw_episode(scene, e, &trace.poses, &log, &path)?;
        }
        let trace = EpisodeTrace {
            poses: trace.poses,
            contacts: trace.contacts,
            stopped,
        };
        Ok((result, trace))
    }
}

/// An episode's path, control step by control step.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeTrace {
    /// The pose before each step and after the last: `steps + 1` poses.
    pub poses: Vec<Pose2>,
    /// Whether the robot was in contact during each step: `steps` flags.
    pub contacts: Vec<bool>,
    /// Whether the episode ended by the agent's Stop (otherwise by the step limit).
    pub stopped: bool,
}

/// The robot's path through an episode.
pub(super) struct Trace {
    pub(super) pose: Pose2,
    pub(super) poses: Vec<Pose2>,
    pub(super) contacts: Vec<bool>,
    pub(super) steps: usize,
    pub(super) collisions: usize,
    pub(super) path_m: f32,
}

impl Trace {
    fn new(start: Pose2) -> Self {
        Self {
            pose: start,
            poses: vec![start],
            contacts: Vec::new(),
            steps: 0,
            collisions: 0,
            path_m: 0.0,
        }
    }

    fn step(&mut self, world: &World, v: f32, omega: f32) -> Result<()> {
        let out = world.step(self.pose, v, omega)?;
        self.path_m += self.pose.position().distance(out.pose.position());
        self.collisions += usize::from(out.collided);
        self.contacts.push(out.collided);
        self.pose = out.pose;
        self.poses.push(out.pose);
        self.steps += 1;
        Ok(())
    }
}
