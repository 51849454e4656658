//! What the benchmark hands an agent at each control step: the robot's sensors
//! ([`Sensors`]: the camera and wheel odometry) and, for the privileged reference agents
//! only, the ground truth ([`Truth`]).
//!
//! [`Sensors`] keeps the true pose in a private field: the camera renders from it and
//! odometry reports it relative to the episode's start, and no agent can read it in the
//! world frame. The boundary is the type system's, not a convention: odometry is there,
//!
//! ```
//! fn where_am_i(sensors: &roamflow::navigation::Sensors<'_>) -> roamflow_world::Pose2 {
//!     sensors.odometry()
//! }
//! ```
//!
//! the pose is not:
//!
//! ```compile_fail
//! fn peek(sensors: &roamflow::navigation::Sensors<'_>) -> roamflow_world::Pose2 {
//!     sensors.pose // private: an agent only gets frames and odometry
//! }
//! ```

use roamflow_world::{Camera, Pose2, RgbdFrame, World, wrap_angle};

use super::graph::RecordedGraph;
use crate::error::Result;

/// The robot's sensors at one control step.
pub struct Sensors<'a> {
    camera: &'a Camera,
    pose: Pose2,
    start: Pose2,
    step: usize,
}

impl<'a> Sensors<'a> {
    /// Sensors of a robot at `pose` that started the episode at `start`, at control step
    /// `step`.
    pub(crate) fn new(camera: &'a Camera, pose: Pose2, start: Pose2, step: usize) -> Self {
        Self {
            camera,
            pose,
            start,
            step,
        }
    }

    /// The camera's RGB-D frame now (rendered on demand: an agent that does not look
    /// costs nothing).
    pub fn frame(&self) -> Result<RgbdFrame> {
        Ok(self.camera.render(self.pose)?)
    }

    /// Wheel odometry: the pose in the frame of the episode's start (x forward, y left,
    /// heading relative to the start's), exact in this simulator.
    pub fn odometry(&self) -> Pose2 {
        let p = self.start.to_local(self.pose.position());
        Pose2::new(p.x, p.y, wrap_angle(self.pose.yaw - self.start.yaw))
    }

    /// Control steps (10 Hz) since the start of the episode.
    pub fn step(&self) -> usize {
        self.step
    }
}

/// The ground truth of a running episode: only the privileged reference agents (the
/// expert, the straight-line agent, oracle localization) receive it.
pub struct Truth<'a> {
    /// The simulator.
    pub world: &'a World,
    /// The graph with its recording poses.
    pub graph: &'a RecordedGraph,
    /// Where the robot started.
    pub start: Pose2,
    /// The goal pose.
    pub goal: Pose2,
    /// The robot's pose now.
    pub pose: Pose2,
}
