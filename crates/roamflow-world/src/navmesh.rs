//! The navigation mesh: free space eroded by the robot radius, shortest paths and
//! geodesic distances, uniform sampling of navigable points, and Habitat-style episodes.
//!
//! The free space is computed with geo's robust boolean operations: every solid is
//! inflated by the robot radius (round joins), the inflated solids are merged, and the
//! result is cut out of the scene's outline shrunk by the radius. Each connected piece of
//! free space becomes one [polyanya](https://docs.rs/polyanya) mesh (a constrained
//! Delaunay triangulation merged into convex polygons). Paths are polyanya's optimal
//! any-angle paths, so the geodesic distance is the true shortest distance for a disc of
//! that radius, up to the inflated corners being drawn as polygons. Merging before
//! triangulating matters: overlapping obstacle rings can trip the triangulator.

use geo::{Area, BooleanOps, Buffer, Coord, LineString, MultiPolygon, Polygon};
use polyanya::{Mesh, Triangulation};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};
use crate::math::{Pose2, Vec2};
use crate::scene::{Bounds, Solid, SolidSource};

/// Sides used to draw a disc obstacle as a polygon.
const DISC_SEGMENTS: usize = 24;

/// Free-space pieces smaller than this (m²) are dropped as numerical slivers.
const MIN_PIECE_AREA: f32 = 1e-3;

/// A navigation mesh for one scene and one robot radius.
pub struct NavMesh {
    /// One mesh per connected piece of free space.
    meshes: Vec<Mesh>,
    /// Triangles of the navigable area (a fan of each convex polygon).
    triangles: Vec<[Vec2; 3]>,
    /// Running sum of triangle areas, for area-weighted sampling.
    cumulative_area: Vec<f32>,
    radius: f32,
}

impl std::fmt::Debug for NavMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavMesh")
            .field("triangles", &self.triangles.len())
            .field("area", &self.area())
            .field("radius", &self.radius)
            .finish()
    }
}

impl NavMesh {
    /// Builds the navmesh of `bounds` minus `solids`, eroded by `radius`.
    ///
    /// The boundary solids of a scene are skipped: the outline itself is eroded.
    pub fn build(bounds: Bounds, solids: &[Solid], radius: f32) -> Result<Self> {
        let free = free_space(bounds, solids, radius.max(0.0));
        let mut meshes = Vec::new();
        let mut triangles = Vec::new();
        for piece in free.0 {
            if piece.unsigned_area() < MIN_PIECE_AREA {
                continue;
            }
            // The triangulator asserts on some degenerate inputs; the boolean operations
            // above make those unlikely, and this turns any that remain into an error.
            let built = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let mut mesh = Triangulation::from_geo_polygon(piece).as_navmesh();
                mesh.merge_polygons();
                mesh.bake();
                mesh
            }));
            let mesh = built.map_err(|_| WorldError::NavMesh {
                reason: "the triangulation of the free space failed on degenerate geometry".into(),
            })?;
            for layer in &mesh.layers {
                for polygon in &layer.polygons {
                    let v: Vec<Vec2> = polygon
                        .vertices
                        .iter()
                        .filter_map(|&i| layer.vertices.get(i as usize))
                        .map(|v| v.coords)
                        .collect();
                    for k in 1..v.len().saturating_sub(1) {
                        triangles.push([v[0], v[k], v[k + 1]]);
                    }
                }
            }
            meshes.push(mesh);
        }
        let mut total = 0.0;
        let cumulative_area = triangles
            .iter()
            .map(|t| {
                total += triangle_area(t);
                total
            })
            .collect();
        Ok(Self {
            meshes,
            triangles,
            cumulative_area,
            radius,
        })
    }

    /// Navigable area in square metres.
    pub fn area(&self) -> f32 {
        self.cumulative_area.last().copied().unwrap_or(0.0)
    }

    /// The robot radius the mesh was eroded by.
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// The navigable triangles (for drawing).
    pub fn triangles(&self) -> &[[Vec2; 3]] {
        &self.triangles
    }

    /// Whether `p` is on the navmesh.
    pub fn contains(&self, p: Vec2) -> bool {
        self.piece_of(p).is_some()
    }

    /// Number of connected pieces of free space.
    pub fn pieces(&self) -> usize {
        self.meshes.len()
    }

    /// The connected piece of free space that contains `p`.
    pub fn piece_of(&self, p: Vec2) -> Option<usize> {
        if !p.is_finite() {
            return None;
        }
        self.meshes.iter().position(|m| m.point_in_mesh(p))
    }

    /// The mesh both points lie on, if they lie on the same one.
    fn common_mesh(&self, a: Vec2, b: Vec2) -> Option<&Mesh> {
        let piece = self.piece_of(a)?;
        let mesh = &self.meshes[piece];
        mesh.point_in_mesh(b).then_some(mesh)
    }

    /// The shortest path from `a` to `b` as corner points (both ends included), or `None`
    /// when either point is off the mesh or the two are not connected.
    pub fn path(&self, a: Vec2, b: Vec2) -> Option<Vec<Vec2>> {
        let mesh = self.common_mesh(a, b)?;
        if a.distance(b) < 1e-6 {
            return Some(vec![a, b]);
        }
        let path = mesh.path(a, b)?;
        let mut points = Vec::with_capacity(path.path.len() + 1);
        points.push(a);
        points.extend(path.path);
        Some(points)
    }

    /// Geodesic (shortest-path) distance from `a` to `b`; `None` when disconnected.
    pub fn geodesic_distance(&self, a: Vec2, b: Vec2) -> Option<f32> {
        let mesh = self.common_mesh(a, b)?;
        if a.distance(b) < 1e-6 {
            return Some(0.0);
        }
        mesh.path(a, b).map(|p| p.length)
    }

    /// A navigable point drawn uniformly by area.
    pub fn sample_point(&self, rng: &mut impl Rng) -> Option<Vec2> {
        let total = self.area();
        if total <= 0.0 {
            return None;
        }
        let target = rng.random::<f32>() * total;
        let k = self
            .cumulative_area
            .partition_point(|&c| c < target)
            .min(self.triangles.len() - 1);
        let [a, b, c] = self.triangles[k];
        let (mut u, mut v) = (rng.random::<f32>(), rng.random::<f32>());
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        Some(a + (b - a) * u + (c - a) * v)
    }
}

/// The scene's outline shrunk by `radius`, minus every solid grown by `radius`.
fn free_space(bounds: Bounds, solids: &[Solid], radius: f32) -> MultiPolygon<f32> {
    let ring = |points: Vec<Vec2>| {
        LineString::from(
            points
                .into_iter()
                .map(|p| Coord { x: p.x, y: p.y })
                .collect::<Vec<_>>(),
        )
    };
    let (min, max) = (
        bounds.min + Vec2::splat(radius),
        bounds.max - Vec2::splat(radius),
    );
    if min.x >= max.x || min.y >= max.y {
        return MultiPolygon(vec![]);
    }
    let outline = Polygon::new(
        ring(vec![
            min,
            Vec2::new(max.x, min.y),
            max,
            Vec2::new(min.x, max.y),
        ]),
        vec![],
    );
    let obstacles = MultiPolygon(
        solids
            .iter()
            .filter(|s| !matches!(s.source, SolidSource::Boundary(_)))
            .map(|s| Polygon::new(ring(s.shape.outline(DISC_SEGMENTS)), vec![]))
            .collect(),
    );
    let grown = if radius > 0.0 {
        obstacles.buffer(radius)
    } else {
        geo::unary_union(&obstacles.0)
    };
    outline.difference(&grown)
}

fn triangle_area(t: &[Vec2; 3]) -> f32 {
    ((t[1] - t[0]).perp_dot(t[2] - t[0]) * 0.5).abs()
}

/// Settings of the episode sampler (Habitat's PointNav generator, adapted).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EpisodeConfig {
    /// Smallest geodesic start-goal distance in metres.
    pub min_geodesic: f32,
    /// Largest geodesic start-goal distance in metres.
    pub max_geodesic: f32,
    /// Episodes whose geodesic/Euclidean ratio is below this are "near-straight" and kept
    /// only with probability `20 (ratio - 0.98)²`, as in Habitat's generator.
    pub straight_ratio: f32,
    /// Start and goal keep at least `radius + clearance_margin` from every obstacle.
    pub clearance_margin: f32,
    /// Attempts before giving up.
    pub max_attempts: usize,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            min_geodesic: 1.5,
            max_geodesic: 10.0,
            straight_ratio: 1.1,
            clearance_margin: 0.05,
            max_attempts: 2_000,
        }
    }
}

/// A navigation episode: a start pose, a goal pose and the distances between them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Where the robot starts.
    pub start: Pose2,
    /// Where it must stop (position and heading).
    pub goal: Pose2,
    /// Shortest-path distance between the positions, in metres.
    pub geodesic_distance: f32,
    /// Straight-line distance between the positions, in metres.
    pub euclidean_distance: f32,
}

impl Episode {
    /// Geodesic over Euclidean distance (1 for a straight episode).
    pub fn ratio(&self) -> f32 {
        self.geodesic_distance / self.euclidean_distance.max(1e-6)
    }
}

/// Draws an episode in Habitat's manner: start and goal uniform on the navmesh, geodesic
/// distance within range, near-straight episodes thinned, random headings.
///
/// `clearance` gives the obstacle distance at a point (the world's distance field).
pub fn sample_episode(
    navmesh: &NavMesh,
    clearance: impl Fn(Vec2) -> f32,
    config: &EpisodeConfig,
    rng: &mut impl Rng,
) -> Result<Episode> {
    let min_clearance = navmesh.radius() + config.clearance_margin;
    let mut last_reason = "the navmesh is empty";
    for _ in 0..config.max_attempts.max(1) {
        let (Some(a), Some(b)) = (navmesh.sample_point(rng), navmesh.sample_point(rng)) else {
            break;
        };
        if clearance(a) < min_clearance || clearance(b) < min_clearance {
            last_reason = "sampled points too close to obstacles";
            continue;
        }
        let Some(geodesic) = navmesh.geodesic_distance(a, b) else {
            last_reason = "start and goal not connected";
            continue;
        };
        if geodesic < config.min_geodesic || geodesic > config.max_geodesic {
            last_reason = "geodesic distance out of range";
            continue;
        }
        let euclidean = a.distance(b);
        let ratio = geodesic / euclidean.max(1e-6);
        if ratio < config.straight_ratio {
            let keep = 20.0 * (ratio - 0.98).powi(2);
            if rng.random::<f32>() > keep {
                last_reason = "near-straight episode thinned out";
                continue;
            }
        }
        let tau = std::f32::consts::TAU;
        let start = Pose2::new(a.x, a.y, rng.random::<f32>() * tau - std::f32::consts::PI);
        let goal = Pose2::new(b.x, b.y, rng.random::<f32>() * tau - std::f32::consts::PI);
        return Ok(Episode {
            start,
            goal,
            geodesic_distance: geodesic,
            euclidean_distance: euclidean,
        });
    }
    Err(WorldError::SamplingFailed {
        attempts: config.max_attempts,
        reason: last_reason.to_string(),
    })
}
