//! Top-down pictures of episodes, in the paper's Fig. 4 style.

use std::path::Path;

use roamflow_world::raster::TopDown;
use roamflow_world::{Pose2, Vec2};

use super::agent::AgentLog;
use super::benchmark::{PreparedEpisode, PreparedScene};
use crate::error::Result;

const GREY: [u8; 3] = [150, 150, 150];
const BLUE: [u8; 3] = [0, 114, 178];
const ORANGE: [u8; 3] = [230, 159, 0];
const GREEN: [u8; 3] = [0, 158, 115];
const RED: [u8; 3] = [213, 94, 0];
const EDGE: [u8; 3] = [140, 140, 205];

/// Candidates in grey and the chosen one in orange at some decisions, the executed path in
/// blue, the graph's edges in lilac, start green, goal red.
pub(crate) fn draw_episode(
    scene: &PreparedScene,
    e: &PreparedEpisode,
    poses: &[Pose2],
    log: &AgentLog,
    path: &Path,
) -> Result<()> {
    let mut top = TopDown::new(scene.world.scene(), 40.0);
    top.draw_navmesh(scene.world.navmesh(), [225, 238, 225]);
    let node_poses = &e.graph.poses;
    for edge in e.graph.graph.map.edges() {
        if let (Some(pa), Some(pb)) = (node_poses.get(edge.a), node_poses.get(edge.b)) {
            top.draw_path(&[pa.position(), pb.position()], EDGE, 1.5);
        }
    }
    // Every 8th decision (4 s apart at 2 Hz), at most 64: enough to read, not a smear.
    for snapshot in log.plans.iter().step_by(8).take(64) {
        let Some(&pose) = poses.get(snapshot.step) else {
            continue;
        };
        for (i, c) in snapshot.candidates.iter().enumerate() {
            let w: Vec<Vec2> = c.iter().map(|p| Vec2::new(p[0], p[1])).collect();
            if i != snapshot.chosen {
                top.draw_trajectory(pose, &w, GREY);
            }
        }
        if let Some(c) = snapshot.candidates.get(snapshot.chosen) {
            let w: Vec<Vec2> = c.iter().map(|p| Vec2::new(p[0], p[1])).collect();
            top.draw_trajectory(pose, &w, ORANGE);
        }
    }
    let executed: Vec<Vec2> = poses.iter().map(|p| p.position()).collect();
    top.draw_path(&executed, BLUE, 2.5);
    top.draw_marker(e.start.position(), GREEN);
    top.draw_marker(e.goal.position(), RED);
    if let Some(&last) = poses.last() {
        top.draw_robot(last, scene.world.robot().radius, BLUE);
    }
    top.save_png(path)?;
    Ok(())
}
