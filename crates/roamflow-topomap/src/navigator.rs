//! Localization on the map through a learned temporal-distance model, and subgoal
//! selection along the shortest path to the goal (the NoMaD/ViNT deployment loop).

use serde::{Deserialize, Serialize};

use crate::error::{BoxError, Result, TopoMapError};
use crate::map::TopoMap;

/// A learned (or toy) temporal-distance model: how far, in the model's units (e.g. waypoint
/// strides), an observation of type `O` is from each node payload of type `I`.
///
/// Batched so that a network can score all candidate nodes in one forward pass. Any
/// `FnMut(&O, &[&I]) -> Result<Vec<f32>, BoxError>` closure is a model; see also
/// [`PairwiseDistance`] for a per-pair function.
pub trait DistanceModel<I, O> {
    /// Predicted temporal distance from `observation` to each of `images`, one per image and
    /// in the same order.
    fn distances(&mut self, observation: &O, images: &[&I]) -> Result<Vec<f32>, BoxError>;
}

impl<I, O, F> DistanceModel<I, O> for F
where
    F: FnMut(&O, &[&I]) -> Result<Vec<f32>, BoxError>,
{
    fn distances(&mut self, observation: &O, images: &[&I]) -> Result<Vec<f32>, BoxError> {
        self(observation, images)
    }
}

/// A [`DistanceModel`] from an infallible per-pair function `f(observation, image)`; handy
/// for tests and toy models.
#[derive(Debug, Clone, Copy)]
pub struct PairwiseDistance<F>(pub F);

impl<I, O, F> DistanceModel<I, O> for PairwiseDistance<F>
where
    F: FnMut(&O, &I) -> f32,
{
    fn distances(&mut self, observation: &O, images: &[&I]) -> Result<Vec<f32>, BoxError> {
        Ok(images
            .iter()
            .map(|image| (self.0)(observation, image))
            .collect())
    }
}

/// Settings of the [`Navigator`]; the defaults are NoMaD's deployment values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavigatorConfig {
    /// Localization window: only nodes at most this many graph hops from the last localized
    /// node are candidates (NoMaD: 4).
    pub radius: usize,
    /// A node counts as reached when its predicted distance is below this, in the model's
    /// units (NoMaD: 3).
    pub close_threshold: f32,
    /// Most images passed to the model in one call (global localization goes in chunks).
    pub batch_size: usize,
    /// If set, and the best distance within the window is above it, the agent is deemed lost
    /// and localizes over the whole map instead. `None` (NoMaD) never relocalizes.
    pub relocalize_above: Option<f32>,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            radius: 4,
            close_threshold: 3.0,
            batch_size: 64,
            relocalize_above: None,
        }
    }
}

impl NavigatorConfig {
    /// Checks the values: a positive `batch_size`, and thresholds that are not NaN.
    pub fn validate(&self) -> Result<()> {
        if self.batch_size == 0 {
            return Err(TopoMapError::InvalidConfig("batch_size must be at least 1"));
        }
        if self.close_threshold.is_nan() {
            return Err(TopoMapError::InvalidConfig("close_threshold is NaN"));
        }
        if self.relocalize_above.is_some_and(f32::is_nan) {
            return Err(TopoMapError::InvalidConfig("relocalize_above is NaN"));
        }
        Ok(())
    }
}

/// The node an observation was matched to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Localization {
    /// The node with the smallest predicted distance (lowest id on ties).
    pub node: usize,
    /// Its predicted distance.
    pub distance: f32,
}

/// What the policy should head for after an [`Navigator::update`].
#[derive(Debug, Clone, PartialEq)]
pub struct Subgoal {
    /// The node whose image is the policy's goal now.
    pub node: usize,
    /// The node the agent localized itself at.
    pub current: usize,
    /// The planned path, from `current` to the goal node (both included).
    pub path: Vec<usize>,
    /// Predicted distance from the observation to the subgoal node.
    pub distance_to_subgoal: f32,
    /// Whether the goal node is the subgoal and is within `close_threshold`.
    pub reached_goal: bool,
}

/// Navigates a [`TopoMap`] without global localization: tracks the node the agent is at,
/// plans to the goal node and hands out subgoals.
///
/// The navigator keeps only node ids; the map and the distance model are passed to each
/// call, so it is independent of the payload and observation types.
#[derive(Debug, Clone, PartialEq)]
pub struct Navigator {
    config: NavigatorConfig,
    current: Option<usize>,
    goal: Option<usize>,
}

impl Navigator {
    /// A navigator with this configuration, not yet started.
    pub fn new(config: NavigatorConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            current: None,
            goal: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &NavigatorConfig {
        &self.config
    }

    /// The last localized node, once started.
    pub fn current(&self) -> Option<usize> {
        self.current
    }

    /// The goal node, once started.
    pub fn goal(&self) -> Option<usize> {
        self.goal
    }

    /// Finds the node that best matches the goal image, over all nodes of the map (in
    /// chunks of `batch_size`). Does not change the navigator's state.
    pub fn localize_goal<I, G, M>(
        &self,
        map: &TopoMap<I>,
        model: &mut M,
        goal_observation: &G,
    ) -> Result<Localization>
    where
        M: DistanceModel<I, G> + ?Sized,
    {
        let all: Vec<usize> = (0..map.len()).collect();
        let distances = evaluate(map, model, goal_observation, &all, self.config.batch_size)?;
        argmin(&all, &distances).ok_or(TopoMapError::EmptyMap)
    }

    /// Starts an episode towards `goal_node`: localizes the agent over all nodes, plans, and
    /// returns the first subgoal. On error the navigator's state is left unchanged.
    pub fn start<I, O, M>(
        &mut self,
        map: &TopoMap<I>,
        model: &mut M,
        observation: &O,
        goal_node: usize,
    ) -> Result<Subgoal>
    where
        M: DistanceModel<I, O> + ?Sized,
    {
        if map.is_empty() {
            return Err(TopoMapError::EmptyMap);
        }
        map.check_node(goal_node)?;
        let all: Vec<usize> = (0..map.len()).collect();
        self.step(map, model, observation, &all, goal_node)
    }

    /// One control step: localizes the agent among the nodes within `radius` hops of its last
    /// estimate (or over the whole map, if `relocalize_above` is set and exceeded), re-plans
    /// to the goal, and picks the subgoal: the first node along the path, starting at the
    /// localized one, that is not already within `close_threshold`. On error the navigator's
    /// state is left unchanged.
    pub fn update<I, O, M>(
        &mut self,
        map: &TopoMap<I>,
        model: &mut M,
        observation: &O,
    ) -> Result<Subgoal>
    where
        M: DistanceModel<I, O> + ?Sized,
    {
        let (Some(current), Some(goal)) = (self.current, self.goal) else {
            return Err(TopoMapError::NotStarted);
        };
        map.check_node(goal)?;
        let window = map.within_hops(current, self.config.radius)?;
        self.step(map, model, observation, &window, goal)
    }

    /// Localizes among `candidates`, plans to `goal` and selects the subgoal.
    fn step<I, O, M>(
        &mut self,
        map: &TopoMap<I>,
        model: &mut M,
        observation: &O,
        candidates: &[usize],
        goal: usize,
    ) -> Result<Subgoal>
    where
        M: DistanceModel<I, O> + ?Sized,
    {
        let batch = self.config.batch_size;
        // Distances known so far this step, so no node is scored twice.
        let mut known: Vec<Option<f32>> = vec![None; map.len()];
        let distances = evaluate(map, model, observation, candidates, batch)?;
        for (&id, &d) in candidates.iter().zip(&distances) {
            known[id] = Some(d);
        }
        let mut here = argmin(candidates, &distances).ok_or(TopoMapError::EmptyMap)?;
        if let Some(lost) = self.config.relocalize_above
            && here.distance > lost
            && candidates.len() < map.len()
        {
            let rest: Vec<usize> = (0..map.len()).filter(|&id| known[id].is_none()).collect();
            let distances = evaluate(map, model, observation, &rest, batch)?;
            for (&id, &d) in rest.iter().zip(&distances) {
                known[id] = Some(d);
            }
            let (all, all_distances): (Vec<usize>, Vec<f32>) = known
                .iter()
                .enumerate()
                .filter_map(|(id, d)| d.map(|d| (id, d)))
                .unzip();
            here = argmin(&all, &all_distances).ok_or(TopoMapError::EmptyMap)?;
        }

        let path = map
            .shortest_path(here.node, goal)?
            .ok_or(TopoMapError::NoPath {
                from: here.node,
                to: goal,
            })?
            .nodes;

        // Advance past the path nodes that are already close. Nodes past the window's edge
        // have not been scored yet; score them one at a time (rare: only at the window edge).
        let mut index = 0;
        let mut distance;
        loop {
            let id = path[index];
            distance = match known[id] {
                Some(d) => d,
                None => {
                    let d = evaluate(map, model, observation, &[id], batch)?[0];
                    known[id] = Some(d);
                    d
                }
            };
            if index + 1 < path.len() && distance < self.config.close_threshold {
                index += 1;
            } else {
                break;
            }
        }
        let node = path[index];
        self.current = Some(here.node);
        self.goal = Some(goal);
        Ok(Subgoal {
            node,
            current: here.node,
            reached_goal: node == goal && distance < self.config.close_threshold,
            distance_to_subgoal: distance,
            path,
        })
    }
}

/// Scores `ids` against `observation` in chunks of `batch`, checking count and NaN.
fn evaluate<I, O, M>(
    map: &TopoMap<I>,
    model: &mut M,
    observation: &O,
    ids: &[usize],
    batch: usize,
) -> Result<Vec<f32>>
where
    M: DistanceModel<I, O> + ?Sized,
{
    let mut out = Vec::with_capacity(ids.len());
    for chunk in ids.chunks(batch.max(1)) {
        let images = chunk
            .iter()
            .map(|&id| {
                map.node(id)
                    .map(|n| &n.image)
                    .ok_or(TopoMapError::UnknownNode { id, len: map.len() })
            })
            .collect::<Result<Vec<&I>>>()?;
        let distances = model
            .distances(observation, &images)
            .map_err(TopoMapError::Model)?;
        if distances.len() != chunk.len() {
            return Err(TopoMapError::DistanceCount {
                expected: chunk.len(),
                got: distances.len(),
            });
        }
        if let Some(i) = distances.iter().position(|d| d.is_nan()) {
            return Err(TopoMapError::NanDistance { node: chunk[i] });
        }
        out.extend(distances);
    }
    Ok(out)
}

/// Smallest distance, lowest id on ties (`ids` ascending, distances free of NaN).
fn argmin(ids: &[usize], distances: &[f32]) -> Option<Localization> {
    ids.iter().zip(distances).fold(
        None,
        |best: Option<Localization>, (&node, &distance)| match best {
            Some(b) if b.distance < distance || (b.distance == distance && b.node < node) => {
                Some(b)
            }
            _ => Some(Localization { node, distance }),
        },
    )
}
