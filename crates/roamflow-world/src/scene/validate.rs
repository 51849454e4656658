//! [`Scene::validate`]: finite numbers, positive sizes, indices in range, non-degenerate
//! polygons, each error saying where.

use super::data::{Footprint, Pattern, Scene};
use super::polygon::polygon_area;
use crate::error::{Result, WorldError};
use crate::math::Vec2;

pub(super) fn invalid(location: impl Into<String>, reason: impl Into<String>) -> WorldError {
    WorldError::InvalidScene {
        location: location.into(),
        reason: reason.into(),
    }
}

fn check_point(location: &str, p: Vec2) -> Result<()> {
    if p.is_finite() {
        Ok(())
    } else {
        Err(invalid(
            location,
            format!("coordinate is not finite: ({}, {})", p.x, p.y),
        ))
    }
}

fn check_positive(location: &str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            location,
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

impl Scene {
    /// Checks that every number is finite, every size positive, every index in range and
    /// every polygon non-degenerate. Free space is checked when a [`World`](crate::World)
    /// is built, since it depends on the robot radius.
    pub fn validate(&self) -> Result<()> {
        check_point("bounds.min", self.bounds.min)?;
        check_point("bounds.max", self.bounds.max)?;
        let size = self.bounds.size();
        if size.x <= 0.0 || size.y <= 0.0 {
            return Err(invalid(
                "bounds",
                format!("max must exceed min, size is {} x {}", size.x, size.y),
            ));
        }
        check_positive("wall_height", self.wall_height)?;
        if self.materials.is_empty() {
            return Err(invalid("materials", "at least one material is needed"));
        }
        let check_material = |location: String, index: usize| -> Result<()> {
            if index < self.materials.len() {
                Ok(())
            } else {
                Err(invalid(
                    location,
                    format!(
                        "material {index} does not exist ({} materials)",
                        self.materials.len()
                    ),
                ))
            }
        };
        for (i, m) in self.materials.iter().enumerate() {
            let ok = match m.pattern {
                Pattern::Plain | Pattern::Painting { .. } => true,
                Pattern::Stripes { period: s, .. }
                | Pattern::Checker { size: s }
                | Pattern::Planks { width: s }
                | Pattern::Speckle { size: s } => s.is_finite() && s > 0.0,
                Pattern::Bricks { width, height } => {
                    width.is_finite() && height.is_finite() && width > 0.0 && height > 0.0
                }
            };
            if !ok {
                return Err(invalid(
                    format!("materials[{i}].pattern"),
                    "pattern sizes must be positive and finite",
                ));
            }
        }
        check_material("ceiling_material".into(), self.ceiling_material)?;
        check_material("default_floor_material".into(), self.default_floor_material)?;
        for (i, w) in self.walls.iter().enumerate() {
            check_point(&format!("walls[{i}].a"), w.a)?;
            check_point(&format!("walls[{i}].b"), w.b)?;
            check_positive(&format!("walls[{i}].thickness"), w.thickness)?;
            if w.a.distance(w.b) < 1e-4 {
                return Err(invalid(
                    format!("walls[{i}]"),
                    "degenerate wall: its two ends coincide",
                ));
            }
            check_material(format!("walls[{i}].material"), w.material)?;
            if let Some(cap) = w.cap_material {
                check_material(format!("walls[{i}].cap_material"), cap)?;
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let loc = format!("obstacles[{i}]");
            match o.footprint {
                Footprint::Box {
                    center,
                    half_extents,
                    yaw,
                } => {
                    check_point(&format!("{loc}.footprint.center"), center)?;
                    check_positive(&format!("{loc}.footprint.half_extents.x"), half_extents.x)?;
                    check_positive(&format!("{loc}.footprint.half_extents.y"), half_extents.y)?;
                    if !yaw.is_finite() {
                        return Err(invalid(format!("{loc}.footprint.yaw"), "not finite"));
                    }
                }
                Footprint::Cylinder { center, radius } => {
                    check_point(&format!("{loc}.footprint.center"), center)?;
                    check_positive(&format!("{loc}.footprint.radius"), radius)?;
                }
            }
            check_positive(&format!("{loc}.height"), o.height)?;
            check_material(format!("{loc}.material"), o.material)?;
        }
        for (i, r) in self.rooms.iter().enumerate() {
            let loc = format!("rooms[{i}]");
            if r.polygon.len() < 3 {
                return Err(invalid(
                    format!("{loc}.polygon"),
                    format!("degenerate polygon: {} vertices, need 3", r.polygon.len()),
                ));
            }
            for (j, p) in r.polygon.iter().enumerate() {
                check_point(&format!("{loc}.polygon[{j}]"), *p)?;
            }
            if polygon_area(&r.polygon).abs() < 1e-4 {
                return Err(invalid(
                    format!("{loc}.polygon"),
                    "degenerate polygon: zero area",
                ));
            }
            check_material(format!("{loc}.floor_material"), r.floor_material)?;
        }
        for (i, d) in self.doors.iter().enumerate() {
            check_point(&format!("doors[{i}].center"), d.center)?;
            check_positive(&format!("doors[{i}].width"), d.width)?;
            for (k, &room) in d.rooms.iter().enumerate() {
                if room >= self.rooms.len() {
                    return Err(invalid(
                        format!("doors[{i}].rooms[{k}]"),
                        format!("room {room} does not exist"),
                    ));
                }
            }
        }
        for (i, p) in self.posters.iter().enumerate() {
            let loc = format!("posters[{i}]");
            if p.wall >= self.walls.len() {
                return Err(invalid(
                    format!("{loc}.wall"),
                    format!("wall {} does not exist", p.wall),
                ));
            }
            check_point(&format!("{loc}.center"), p.center)?;
            check_point(&format!("{loc}.normal"), p.normal)?;
            check_positive(&format!("{loc}.width"), p.width)?;
            if !(p.bottom.is_finite() && p.top.is_finite() && p.top > p.bottom) {
                return Err(invalid(loc, "top must be above bottom"));
            }
            check_material(format!("posters[{i}].material"), p.material)?;
        }
        Ok(())
    }
}
