//! [`ShadowAgent`]: the expert drives, a learned agent only proposes (a diagnostic, not in
//! the paper).
//!
//! At every control step the learned agent sees the same sensors as if it drove (it
//! localizes, picks its subgoal image and plans at its own schedule) but its commands are
//! dropped; the Hybrid A* expert's are executed. The benchmark scores the learned agent's
//! plans against the expert's path ([`PlanError`](crate::navigation::PlanError)): the
//! policy's imitation error at the demonstrator's own states with the deployment's
//! images, subgoals and localization, which the offline metrics (on recorded goals)
//! and the closed loop (after compounding errors) both miss. The episode's success, path
//! and collisions are the expert's.

use super::{AgentLog, Command, ExpertAgent, PrivilegedAgent, Sensors, Task, Truth};
use crate::error::Result;

/// The expert drives, `learner` proposes (see the [module](self) docs).
pub struct ShadowAgent<A> {
    expert: ExpertAgent,
    learner: A,
    /// The learner said Stop: it is not asked again this episode.
    learner_stopped: bool,
}

impl<A: PrivilegedAgent> ShadowAgent<A> {
    /// `learner` shadowing `expert`.
    pub fn new(expert: ExpertAgent, learner: A) -> Self {
        Self {
            expert,
            learner,
            learner_stopped: false,
        }
    }
}

impl<A: PrivilegedAgent> PrivilegedAgent for ShadowAgent<A> {
    fn label(&self) -> String {
        format!("{}_shadowing_expert", self.learner.label())
    }

    fn begin_episode(&mut self, task: &Task<'_>, truth: &Truth<'_>) -> Result<()> {
        self.learner_stopped = false;
        self.expert.begin_episode(task, truth)?;
        self.learner.begin_episode(task, truth)
    }

    fn control(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: &Truth<'_>,
    ) -> Result<Command> {
        if !self.learner_stopped {
            let proposed = self.learner.control(task, sensors, truth)?;
            self.learner_stopped = proposed == Command::Stop;
        }
        self.expert.control(task, sensors, truth)
    }

    /// The learner's log: its plans, localizations and goal estimates, made along the
    /// expert's path.
    fn end_episode(&mut self) -> AgentLog {
        self.expert.end_episode();
        self.learner.end_episode()
    }
}
