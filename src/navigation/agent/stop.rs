//! The learned agent's Stop decision.
//!
//! **The paper's rule** ([`StopConfig::paper`]): Stop once the navigator recognises the
//! goal's node (it is the subgoal and the distance head puts it within the close
//! threshold) and, heading for the goal image itself from there, the distance head puts
//! the goal image within [`StopConfig::stop_distance`]. On a route graph the goal node's
//! image is the goal image, so the two tests agree: NoMaD's "the closest node is the last
//! node".
//!
//! **The default** ([`StopConfig::default`], since 2026-12-24) is the paper's rule with one
//! heuristic that is **not in the paper**: a turn in place before Stop
//! ([`StopConfig::align_before_stop`]), which faces the robot where the goal image matches
//! best. It is the only option that val has shown to help: over 400 paired val route
//! episodes per family with the shipped Stage I checkpoint, apartment SR 18.5% → 22.5%
//! (+4.0 [+1.2, +6.8] points), offices 5.5% → 6.2% (within noise), nothing else changed
//! (`docs/results.md`, "Session 25: the turn before Stop over 400 val episodes").
//!
//! Every other option here is a heuristic that is **not in the paper** either, added while
//! the Stage I policy failed to stop where it should (sessions 5–7 of `docs/results.md`).
//! They are off by default; [`StopConfig::heuristics`] turns on the set that was the
//! default until 2026-12-16 (chosen then on val episodes of coverage graphs), for
//! comparison: testing the goal image at every decision ([`StopRule::EveryDecision`], with
//! [`StopConfig::approach_distance`]), several decisions in a row
//! ([`StopConfig::confirmations`]), the turn in place before Stop and looks around in place
//! ([`StopConfig::look_around_distance`], [`StopConfig::look_around_at_goal_node`],
//! [`StopConfig::look_around_within_hops`]).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Degrees of heading between two looks at the goal image while turning in place.
pub const LOOK_DEG: f32 = 11.5;

/// Fewest control steps between two looks around: 5 s, so that the robot has moved on
/// before it looks again.
pub const LOOK_AROUND_EVERY_STEPS: usize = 50;

/// When the goal image is tested for Stop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopRule {
    /// Only once the navigator has reached the goal's node (the paper's rule).
    #[default]
    GoalNode,
    /// At every decision: while the subgoal is a graph node, the distance head also
    /// compares the frame with the goal image (one more encoder pass, counted in the
    /// decision's time). Not in the paper.
    EveryDecision,
}

impl StopRule {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["goal-node", "every-decision"];
}

impl std::str::FromStr for StopRule {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "goal-node" => Ok(Self::GoalNode),
            "every-decision" => Ok(Self::EveryDecision),
            other => Err(Error::config(
                "stop rule",
                format!("unknown stop rule `{other}`: expected goal-node or every-decision"),
            )),
        }
    }
}

/// Settings of the learned agent's Stop decision (see the [module](self) docs: only
/// `rule: GoalNode` and `stop_distance` are the paper's; the default adds the turn before
/// Stop, [`StopConfig::paper`] is the paper's rule alone).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StopConfig {
    /// When the goal image is tested. Default [`StopRule::GoalNode`] (the paper's).
    pub rule: StopRule,
    /// Stop when the distance head puts the goal image within this many strides.
    /// Default 3 (the navigator's close threshold, NoMaD's).
    pub stop_distance: f32,
    /// Stop only once this many decisions in a row put the goal within
    /// [`StopConfig::stop_distance`] (1: at the first). Not in the paper. Default 1.
    pub confirmations: usize,
    /// With [`StopRule::EveryDecision`]: when the distance head puts the goal image within
    /// this many strides, the policy is given the goal image instead of the next node's
    /// (0: only at the goal's node). Not in the paper. Default 0.
    pub approach_distance: f32,
    /// Before Stop, turn once in place, compare a view every [`LOOK_DEG`] with the goal
    /// image, and turn back to the heading the distance head likes best (64–77 steps).
    /// Not in the paper. Default true since 2026-12-24 (val: apartment SR +4.0 points over
    /// 400 paired episodes, see the [module](self) docs); false in [`StopConfig::paper`].
    pub align_before_stop: bool,
    /// When a decision that does not stop puts the goal image within this many strides,
    /// turn once in place looking for it, and stop facing the best view if that one is
    /// within [`StopConfig::stop_distance`]; otherwise go on from the best heading. At most
    /// once every [`LOOK_AROUND_EVERY_STEPS`]. Not in the paper. 0 (default): never.
    pub look_around_distance: f32,
    /// Also look around once the navigator has reached the goal's node. Not in the paper.
    /// Default false.
    pub look_around_at_goal_node: bool,
    /// Also look around while the graph path from the localized node to the goal's node
    /// has at most this many hops. Not in the paper. Default `None`: never.
    pub look_around_within_hops: Option<usize>,
}

impl Default for StopConfig {
    /// The paper's rule plus the turn before Stop (not in the paper; see the
    /// [module](self) docs).
    fn default() -> Self {
        Self {
            align_before_stop: true,
            ..Self::paper()
        }
    }
}

impl StopConfig {
    /// The paper's Stop rule alone (`navigate --align-before-stop false`): the default
    /// until 2026-12-24.
    pub fn paper() -> Self {
        Self {
            rule: StopRule::GoalNode,
            stop_distance: 3.0,
            confirmations: 1,
            approach_distance: 0.0,
            align_before_stop: false,
            look_around_distance: 0.0,
            look_around_at_goal_node: false,
            look_around_within_hops: None,
        }
    }

    /// The heuristics that were the harness's defaults until 2026-12-16 (none in the
    /// paper; chosen on val episodes of coverage graphs, sessions 5–7 of
    /// `docs/results.md`): the goal image tested at every decision, the goal image as the
    /// policy's target once within 5 strides, a turn before Stop, and a look around at the
    /// goal's node.
    pub fn heuristics() -> Self {
        Self {
            rule: StopRule::EveryDecision,
            stop_distance: 3.0,
            confirmations: 1,
            approach_distance: 5.0,
            align_before_stop: true,
            look_around_distance: 0.0,
            look_around_at_goal_node: true,
            look_around_within_hops: Some(0),
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.confirmations == 0 {
            return Err(Error::config(
                "stop.confirmations",
                "must be >= 1 (0 would never stop)",
            ));
        }
        if self.stop_distance.is_nan()
            || self.approach_distance.is_nan()
            || self.look_around_distance.is_nan()
        {
            return Err(Error::config("stop", "distances must not be NaN"));
        }
        Ok(())
    }
}

/// A turn in place that compares a view every [`LOOK_DEG`] with the goal image, then
/// turns back (the shorter way) to the heading whose view the distance head put nearest.
/// Driven one control step at a time by the learned agent.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct InPlaceLook {
    /// Scan steps done so far.
    k: usize,
    /// Scan steps in a full turn.
    steps: usize,
    /// A look every this many scan steps.
    look_every: usize,
    /// Best estimate so far and the odometry heading it was seen at.
    best: (f32, f32),
    /// Steps left to turn back (`None` while scanning).
    back_left: Option<usize>,
}

/// What the look asks for at this step.
pub(crate) enum LookStep {
    /// Look at the goal image now (render and compare), then call [`InPlaceLook::after_look`].
    Look,
    /// Turn at this rate for one step.
    Turn(f32),
    /// Done: the best estimate seen (strides; infinite if none).
    Done(f32),
}

impl InPlaceLook {
    /// A look for a robot that turns `turn` radians per step at most (`None` if it cannot
    /// turn, or the rate is NaN).
    pub(crate) fn new(turn: f32) -> Option<Self> {
        if turn.is_nan() || turn <= 0.0 {
            return None;
        }
        Some(Self {
            k: 0,
            steps: (std::f32::consts::TAU / turn).ceil() as usize,
            look_every: ((LOOK_DEG.to_radians() / turn).round() as usize).max(1),
            best: (f32::INFINITY, 0.0),
            back_left: None,
        })
    }

    /// The next thing to do with the robot at heading `yaw` (odometry), turning at most
    /// `omega_max` rad/s with a control period `dt`. `looked` is the estimate of a look
    /// asked for at this step, once taken.
    pub(crate) fn next(
        &mut self,
        yaw: f32,
        omega_max: f32,
        dt: f32,
        looked: Option<f32>,
    ) -> LookStep {
        if self.back_left.is_none() {
            let due = self.k.is_multiple_of(self.look_every);
            match looked {
                None if due => return LookStep::Look,
                Some(d) if d < self.best.0 => self.best = (d, yaw),
                _ => {}
            }
            if self.k < self.steps {
                self.k += 1;
                return LookStep::Turn(omega_max);
            }
            self.back_left = Some(self.steps / 2 + 1);
        }
        let left = self.back_left.as_mut().expect("turning back");
        let error = roamflow_world::wrap_angle(self.best.1 - yaw);
        if *left == 0 || error.abs() < 1e-3 || !self.best.0.is_finite() {
            return LookStep::Done(self.best.0);
        }
        *left -= 1;
        LookStep::Turn((error / dt).clamp(-omega_max, omega_max))
    }
}
