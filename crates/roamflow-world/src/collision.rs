//! Collision and distance queries for a disc robot, on parry2d.
//!
//! All of the scene's [`Solid`]s go into one parry [`Compound`] (a BVH over cuboids and
//! balls). On top of it this module answers the three questions the simulator asks:
//! how far is the nearest obstacle from a point ([`CollisionWorld::clearance`]), is a disc
//! free there ([`CollisionWorld::is_free`]), and how far along a motion can a disc go
//! before it touches something ([`CollisionWorld::sweep`]). Sweeps use conservative
//! advancement: along a path whose points move at most `L` metres per unit of its
//! parameter, a step of `(clearance - radius) / L` can never pass through an obstacle,
//! so the result is exact to within [`CONTACT_TOLERANCE`] and never tunnels.

use parry2d::math::Pose;
use parry2d::query::{PointQuery, Ray, RayCast};
use parry2d::shape::{Ball, Compound, Cuboid, SharedShape};

use crate::math::Vec2;
use crate::scene::{Solid, SolidShape};

/// A disc is in contact when its clearance is within this many metres of its radius.
pub const CONTACT_TOLERANCE: f32 = 1e-4;

/// Step (metres) used to test whether a disc in contact is moving away from the obstacle.
const PROBE_STEP: f32 = 1e-3;

/// The solids of a scene, ready for queries.
#[derive(Clone)]
pub struct CollisionWorld {
    compound: Compound,
    solids: Vec<Solid>,
}

impl std::fmt::Debug for CollisionWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CollisionWorld")
            .field("solids", &self.solids.len())
            .finish()
    }
}

/// Where a ray first meets a solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Ray parameter: the hit is at `origin + t * direction`.
    pub t: f32,
    /// Outward surface normal at the hit.
    pub normal: Vec2,
    /// Index of the solid hit, into [`CollisionWorld::solids`].
    pub solid: usize,
}

/// How far a swept disc got.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sweep {
    /// Fraction of the path travelled, in [0, 1].
    pub fraction: f32,
    /// Whether the disc stopped on contact before the end.
    pub blocked: bool,
}

/// Distance between two solid footprints (0 when they touch or overlap).
pub fn footprint_distance(a: &SolidShape, b: &SolidShape) -> f32 {
    let (pa, sa) = shape_of_footprint(a);
    let (pb, sb) = shape_of_footprint(b);
    parry2d::query::distance(&pa, sa.as_ref(), &pb, sb.as_ref())
        .map(|d| d.distance)
        .unwrap_or(0.0)
}

fn shape_of(solid: &Solid) -> (Pose, SharedShape) {
    shape_of_footprint(&solid.shape)
}

fn shape_of_footprint(shape: &SolidShape) -> (Pose, SharedShape) {
    match *shape {
        SolidShape::Rect { center, half, yaw } => {
            (Pose::new(center, yaw), SharedShape::new(Cuboid::new(half)))
        }
        SolidShape::Disc { center, radius } => (
            Pose::from_translation(center),
            SharedShape::new(Ball::new(radius)),
        ),
    }
}

impl CollisionWorld {
    /// Builds the query structure for these solids.
    pub fn new(solids: Vec<Solid>) -> Self {
        let parts = solids.iter().map(shape_of).collect();
        Self {
            compound: Compound::new(parts),
            solids,
        }
    }

    /// The solids, in the order given to [`CollisionWorld::new`].
    pub fn solids(&self) -> &[Solid] {
        &self.solids
    }

    /// Signed distance from `p` to the nearest solid surface: positive in free space,
    /// negative inside a solid. Not finite for a non-finite point.
    pub fn clearance(&self, p: Vec2) -> f32 {
        if !p.is_finite() {
            return f32::NAN;
        }
        let outside = self.compound.project_local_point(p, true);
        if !outside.is_inside {
            return p.distance(outside.point);
        }
        let boundary = self.compound.project_local_point(p, false);
        -p.distance(boundary.point)
    }

    /// The nearest point on any solid's surface and the signed clearance.
    pub fn nearest(&self, p: Vec2) -> (Vec2, f32) {
        let proj = self.compound.project_local_point(p, false);
        let d = p.distance(proj.point);
        (proj.point, if proj.is_inside { -d } else { d })
    }

    /// Whether a disc of `radius` centred at `p` touches nothing.
    pub fn is_free(&self, p: Vec2, radius: f32) -> bool {
        self.clearance(p) >= radius - CONTACT_TOLERANCE
    }

    /// Moves a disc along `path(s)`, `s` from 0 to 1, and stops it at the first contact.
    ///
    /// `lipschitz` bounds how far `path` moves per unit of `s` (the path length for a
    /// straight segment or an arc). A disc that starts in contact may still move away
    /// from the obstacle: a step is blocked only when it would bring the disc closer.
    pub fn sweep(&self, path: impl Fn(f32) -> Vec2, lipschitz: f32, radius: f32) -> Sweep {
        if lipschitz <= 0.0 {
            return Sweep {
                fraction: 1.0,
                blocked: false,
            };
        }
        let mut s = 0.0f32;
        let mut clearance = self.clearance(path(0.0));
        // Enough iterations for any path in a building-sized scene.
        for _ in 0..10_000 {
            if s >= 1.0 {
                return Sweep {
                    fraction: 1.0,
                    blocked: false,
                };
            }
            let gap = clearance - radius;
            let step = if gap > CONTACT_TOLERANCE {
                gap / lipschitz
            } else {
                // In contact: move on only if the next small step does not go deeper.
                let probe = (s + PROBE_STEP / lipschitz).min(1.0);
                let c = self.clearance(path(probe));
                if c + 1e-6 < clearance || c < radius - 10.0 * CONTACT_TOLERANCE {
                    return Sweep {
                        fraction: s,
                        blocked: true,
                    };
                }
                probe - s
            };
            s = (s + step).min(1.0);
            clearance = self.clearance(path(s));
            if clearance < radius - CONTACT_TOLERANCE {
                // Numerical overshoot: back up to the last safe parameter.
                s = (s - step).max(0.0);
                return Sweep {
                    fraction: s,
                    blocked: true,
                };
            }
        }
        Sweep {
            fraction: s,
            blocked: true,
        }
    }

    /// Whether a disc can slide in a straight line from `a` to `b` without contact.
    pub fn segment_is_free(&self, a: Vec2, b: Vec2, radius: f32) -> bool {
        let sweep = self.sweep(|s| a.lerp(b, s), a.distance(b), radius);
        !sweep.blocked && self.is_free(a, radius)
    }

    /// The first solid hit by the ray `origin + t * direction`, `t` in `[0, max_t]`.
    pub fn cast_ray(&self, origin: Vec2, direction: Vec2, max_t: f32) -> Option<RayHit> {
        let ray = Ray::new(origin, direction);
        let hit = self
            .compound
            .cast_local_ray_and_get_normal(&ray, max_t, true)?;
        // Compound rays report the part in the feature's sub-shape id.
        let part = self.part_of(origin + direction * hit.time_of_impact);
        Some(RayHit {
            t: hit.time_of_impact,
            normal: hit.normal,
            solid: part,
        })
    }

    /// The solid whose surface is nearest to `p`.
    fn part_of(&self, p: Vec2) -> usize {
        let proj = self.compound.project_local_point(p, false);
        proj.subshape as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::SolidSource;

    fn wall_at_x(x: f32) -> Solid {
        Solid {
            shape: SolidShape::Rect {
                center: Vec2::new(x + 0.05, 0.0),
                half: Vec2::new(0.05, 5.0),
                yaw: 0.0,
            },
            height: 2.5,
            material: 0,
            cap_material: None,
            source: SolidSource::Wall(0),
        }
    }

    #[test]
    fn clearance_is_signed_distance() {
        let world = CollisionWorld::new(vec![wall_at_x(2.0)]);
        assert!((world.clearance(Vec2::new(0.5, 0.0)) - 1.5).abs() < 1e-5);
        assert!((world.clearance(Vec2::new(2.03, 0.0)) + 0.03).abs() < 1e-5);
        assert!(world.is_free(Vec2::new(1.8, 0.0), 0.18));
        assert!(!world.is_free(Vec2::new(1.85, 0.0), 0.18));
        assert!(world.clearance(Vec2::new(f32::NAN, 0.0)).is_nan());
    }

    #[test]
    fn sweep_stops_at_contact_and_allows_moving_away() {
        let world = CollisionWorld::new(vec![wall_at_x(2.0)]);
        let (a, b) = (Vec2::new(0.0, 0.0), Vec2::new(3.0, 0.0));
        let sweep = world.sweep(|s| a.lerp(b, s), 3.0, 0.18);
        assert!(sweep.blocked);
        let stop = a.lerp(b, sweep.fraction);
        assert!((stop.x - 1.82).abs() < 2e-3, "stopped at {stop}");
        // From contact, moving back is free, moving further is blocked at once.
        let back = world.sweep(|s| stop.lerp(Vec2::new(0.0, 0.0), s), stop.x, 0.18);
        assert!(!back.blocked);
        let further = world.sweep(|s| stop.lerp(Vec2::new(2.5, 0.0), s), 0.7, 0.18);
        assert!(further.blocked && further.fraction < 0.01);
        // Along the wall (tangent) is allowed.
        let along = world.sweep(|s| stop.lerp(stop + Vec2::new(0.0, 1.0), s), 1.0, 0.18);
        assert!(!along.blocked, "{along:?}");
    }

    #[test]
    fn ray_hits_the_near_face() {
        let world = CollisionWorld::new(vec![wall_at_x(2.0)]);
        let hit = world
            .cast_ray(Vec2::ZERO, Vec2::new(1.0, 0.0), 10.0)
            .unwrap();
        assert!((hit.t - 2.0).abs() < 1e-5);
        assert!((hit.normal - Vec2::new(-1.0, 0.0)).length() < 1e-5);
        assert_eq!(hit.solid, 0);
        assert!(
            world
                .cast_ray(Vec2::ZERO, Vec2::new(-1.0, 0.0), 10.0)
                .is_none()
        );
    }
}
