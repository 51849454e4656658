//! Distance models for the graph's localization: the policy's distance head, and the
//! truth (geodesic distance to the nodes' recording poses).

use roamflow_topomap::BoxError;
use roamflow_topomap::DistanceModel;
use roamflow_world::{Pose2, RgbdFrame};

use crate::error::Error;
use crate::navigation::agent::Truth;
use crate::navigation::graph::NodeViews;
use crate::policy::{InferencePolicy, Observation};

/// The policy's distance head as the graph's distance model: a node's distance is the
/// smallest over its localization views.
pub(super) struct HeadDistance<'a> {
    pub(super) policy: &'a InferencePolicy<'a>,
}

/// What a distance is measured from: the current frame, or (for goal localization) the
/// node's own view against the goal image.
pub(super) enum Query<'a> {
    Frame(&'a RgbdFrame),
    GoalImage(&'a [u8]),
}

impl DistanceModel<NodeViews, Query<'_>> for HeadDistance<'_> {
    fn distances(
        &mut self,
        query: &Query<'_>,
        images: &[&NodeViews],
    ) -> std::result::Result<Vec<f32>, BoxError> {
        let mut owners = Vec::new();
        let mut observations = Vec::new();
        let mut goals: Vec<&[u8]> = Vec::new();
        for (i, node) in images.iter().enumerate() {
            for (j, &k) in node.localization_views.iter().enumerate() {
                owners.push(i);
                match query {
                    Query::Frame(f) => {
                        observations.push(Observation::from(*f));
                        goals.push(&node.views[k]);
                    }
                    Query::GoalImage(g) => {
                        observations.push(Observation {
                            rgb: &node.views[k],
                            depth: &node.localization_depths[j],
                        });
                        goals.push(g);
                    }
                }
            }
        }
        let mut best = vec![f32::INFINITY; images.len()];
        for (chunk_o, (chunk_g, chunk_i)) in observations
            .chunks(64)
            .zip(goals.chunks(64).zip(owners.chunks(64)))
        {
            let d = match query {
                Query::Frame(f) => self
                    .policy
                    .distances_to_many(&Observation::from(*f), chunk_g)?,
                Query::GoalImage(_) => self.policy.distances(chunk_o, chunk_g)?,
            };
            for (&i, v) in chunk_i.iter().zip(d) {
                best[i] = best[i].min(v);
            }
        }
        Ok(best)
    }
}

/// The truth as a distance model: geodesic distance from the robot to each node's
/// recording pose (straight-line where the robot is off the navmesh), in strides of
/// `stride_m` (the action space's waypoint spacing, the distance head's unit).
pub(crate) struct PoseDistance<'a, 't> {
    pub(crate) truth: &'a Truth<'t>,
    pub(crate) stride_m: f32,
}

impl DistanceModel<NodeViews, Pose2> for PoseDistance<'_, '_> {
    fn distances(
        &mut self,
        pose: &Pose2,
        images: &[&NodeViews],
    ) -> std::result::Result<Vec<f32>, BoxError> {
        Ok(images
            .iter()
            .map(|n| {
                self.truth
                    .graph
                    .poses
                    .get(n.node)
                    .map(|q| {
                        // Off the (radius-eroded) navmesh, e.g. brushing a wall, there is
                        // no geodesic: the straight line is the best guess.
                        self.truth
                            .world
                            .geodesic_distance(pose.position(), q.position())
                            .unwrap_or_else(|| pose.position().distance(q.position()))
                    })
                    .map_or(f32::INFINITY, |d| d / self.stride_m)
            })
            .collect())
    }
}

pub(crate) fn topo(e: roamflow_topomap::TopoMapError) -> Error {
    Error::Input {
        what: "topological navigation",
        reason: e.to_string(),
    }
}
