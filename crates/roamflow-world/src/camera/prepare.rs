//! The [`Camera`] and its set-up for one scene: solids as prisms under a BVH, the used
//! materials baked into textures, posters per wall, the floor raster and per-row tables.

use parry2d::bounding_volume::Aabb;
use parry2d::partitioning::{Bvh, BvhBuildStrategy};

use super::config::CameraConfig;
use super::floor::FloorRaster;
use super::frame::RgbdFrame;
use super::prism::{PosterInfo, Prism, Shape};
use super::shading::{CEILING_SHADE, FLOOR_SHADE, fixed, fog};
use super::texture::{Texture, Weights, bake_material, bake_poster};
use crate::error::{Result, WorldError};
use crate::math::Vec2;
use crate::scene::{Pattern, Scene, SolidShape, SolidSource};

/// A first-person RGB-D camera for one scene. Build once with [`Camera::new`], then
/// [`Camera::render`] (or [`Camera::render_into`], which reuses a frame) at any pose.
#[derive(Clone)]
pub struct Camera {
    pub(super) config: CameraConfig,
    pub(super) prisms: Vec<Prism>,
    pub(super) posters: Vec<PosterInfo>,
    pub(super) bvh: Bvh,
    /// One texture per material.
    pub(super) textures: Vec<Texture>,
    pub(super) poster_textures: Vec<Texture>,
    pub(super) floor: FloorRaster,
    pub(super) ceiling_material: usize,
    pub(super) wall_height: f32,
    /// Largest ray parameter worth looking at.
    pub(super) max_t: f32,
    pub(super) focal: f32,
    pub(super) inv_focal: f32,
    /// Per column: the image-plane offset `c_i * tan(hfov / 2)`.
    pub(super) col_offset: Vec<f32>,
    /// Per row: `j + 0.5 - H / 2` (positive below the horizon).
    pub(super) row_dy: Vec<f32>,
    /// Per row: `1 / row_dy`, 0 on the horizon.
    pub(super) row_inv_dy: Vec<f32>,
    /// Per row: depth of the floor (below the horizon) or the ceiling (above), 0 on the
    /// horizon.
    pub(super) row_plane_z: Vec<f32>,
    /// Per row: fixed-point shade of the floor or ceiling.
    pub(super) row_plane_shade: Vec<u32>,
}

impl std::fmt::Debug for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Camera")
            .field("config", &self.config)
            .field("solids", &self.prisms.len())
            .field("posters", &self.posters.len())
            .field("materials", &self.textures.len())
            .finish()
    }
}

impl Camera {
    /// Prepares a camera for `scene`: its solids, a BVH over them, the materials baked
    /// into textures, the posters per wall and the floor-material raster.
    ///
    /// Errors: an invalid scene, or a configuration out of range (zero image size, a
    /// field of view outside (0, 180) degrees, a camera not below the ceiling, ...).
    pub fn new(scene: &Scene, config: CameraConfig) -> Result<Camera> {
        scene.validate()?;
        config.validate()?;
        if config.height_m >= scene.wall_height {
            return Err(WorldError::InvalidConfig {
                field: "camera.height_m",
                reason: format!(
                    "the camera at {} m must be below the ceiling at {} m",
                    config.height_m, scene.wall_height
                ),
            });
        }
        if scene.materials.len() > u16::MAX as usize {
            return Err(WorldError::InvalidScene {
                location: "materials".into(),
                reason: format!(
                    "at most {} materials are supported, got {}",
                    u16::MAX,
                    scene.materials.len()
                ),
            });
        }
        let solids = scene.solids();
        // Bake only the materials some surface shows (scenes often carry a palette of
        // unused ones); the others get a one-texel texture of their colour.
        let mut used = vec![false; scene.materials.len()];
        for s in &solids {
            used[s.material] = true;
            if let Some(cap) = s.cap_material {
                used[cap] = true;
            }
        }
        for r in &scene.rooms {
            used[r.floor_material] = true;
        }
        used[scene.ceiling_material] = true;
        used[scene.default_floor_material] = true;
        let mut patterns: Vec<(Pattern, Weights)> = Vec::new();
        let mut textures = Vec::with_capacity(scene.materials.len());
        for (m, &used) in scene.materials.iter().zip(&used) {
            let pattern = if used { m.pattern } else { Pattern::Plain };
            let known = patterns.iter().position(|(p, _)| *p == pattern);
            let weights = match known {
                Some(k) => Some(&patterns[k].1),
                None => match Weights::of(&pattern) {
                    Some(weights) => {
                        patterns.push((pattern, weights));
                        patterns.last().map(|(_, w)| w)
                    }
                    None => None,
                },
            };
            textures.push(match weights {
                Some(weights) => weights.colourize(m.color, m.accent),
                None => bake_material(m),
            });
        }

        let mut prisms = Vec::with_capacity(solids.len());
        let mut posters = Vec::new();
        let mut poster_textures = Vec::new();
        let mut aabbs = Vec::with_capacity(solids.len());
        for solid in &solids {
            let shape = match solid.shape {
                SolidShape::Rect { center, half, yaw } => Shape::Rect {
                    center,
                    axis: Vec2::from_angle(yaw),
                    half,
                },
                SolidShape::Disc { center, radius } => Shape::Disc { center, radius },
            };
            let start = posters.len() as u32;
            if let (SolidSource::Wall(w), Shape::Rect { center, axis, half }) =
                (solid.source, shape)
            {
                for p in scene.posters.iter().filter(|p| p.wall == w) {
                    let along = (p.center - center).dot(axis);
                    let side = if p.normal.dot(axis.perp()) >= 0.0 {
                        1.0
                    } else {
                        -1.0
                    };
                    let half_width = (p.width * 0.5).min(half.x);
                    poster_textures.push(bake_poster(
                        &scene.materials[p.material],
                        2.0 * half_width,
                        p.top - p.bottom,
                    ));
                    posters.push(PosterInfo {
                        along,
                        half_width,
                        side,
                        bottom: p.bottom,
                        top: p.top,
                        texture: poster_textures.len() - 1,
                    });
                }
            }
            let (lo, hi) = solid.shape.aabb();
            aabbs.push(Aabb::new(lo, hi));
            prisms.push(Prism {
                shape,
                height: solid.height,
                full: solid.height >= scene.wall_height - 1e-4,
                material: solid.material,
                cap_material: solid.cap_material.unwrap_or(solid.material),
                posters: (start, posters.len() as u32),
            });
        }
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);

        let (w, h) = (config.width, config.height);
        let focal = config.focal_length();
        let tan_half = (config.hfov_deg.to_radians() * 0.5).tan();
        let col_offset = (0..w)
            .map(|i| (2.0 * (i as f32 + 0.5) / w as f32 - 1.0) * tan_half)
            .collect();
        let row_dy: Vec<f32> = (0..h).map(|j| j as f32 + 0.5 - h as f32 * 0.5).collect();
        let row_inv_dy = row_dy
            .iter()
            .map(|&dy| if dy != 0.0 { 1.0 / dy } else { 0.0 })
            .collect();
        let row_plane_z: Vec<f32> = row_dy
            .iter()
            .map(|&dy| {
                if dy > 0.0 {
                    focal * config.height_m / dy
                } else if dy < 0.0 {
                    focal * (scene.wall_height - config.height_m) / -dy
                } else {
                    0.0
                }
            })
            .collect();
        let row_plane_shade = row_dy
            .iter()
            .zip(&row_plane_z)
            .map(|(&dy, &z)| fixed(if dy > 0.0 { FLOOR_SHADE } else { CEILING_SHADE } * fog(z)))
            .collect();
        let diagonal = (scene.bounds.size() + Vec2::splat(1.0)).length();

        Ok(Camera {
            config,
            prisms,
            posters,
            bvh,
            textures,
            poster_textures,
            floor: FloorRaster::new(scene),
            ceiling_material: scene.ceiling_material,
            wall_height: scene.wall_height,
            max_t: 4.0 * diagonal + 100.0,
            focal,
            inv_focal: 1.0 / focal,
            col_offset,
            row_dy,
            row_inv_dy,
            row_plane_z,
            row_plane_shade,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// Focal length in pixels.
    pub fn focal_length(&self) -> f32 {
        self.focal
    }

    /// Height of the ceiling (the scene's wall height) in metres.
    pub fn ceiling_height(&self) -> f32 {
        self.wall_height
    }

    /// A new frame of the configured size.
    pub fn new_frame(&self) -> RgbdFrame {
        RgbdFrame::new(self.config.width, self.config.height, self.config.max_depth)
    }
}

#[cfg(test)]
mod tests {
    use super::super::config::CameraNoise;
    use super::super::fixtures::{camera, hall, wall_ahead};
    use super::*;
    use crate::math::Pose2;

    #[test]
    fn bad_poses_and_configs_are_errors() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 1));
        let cam = camera(&scene);
        assert!(matches!(
            cam.render(Pose2::new(f32::NAN, 0.0, 0.0)),
            Err(WorldError::NonFinite { .. })
        ));
        assert!(cam.render(Pose2::new(0.0, 0.0, f32::INFINITY)).is_err());
        let mut frame = cam.new_frame();
        assert!(
            cam.render_into(Pose2::new(0.0, f32::NAN, 0.0), &mut frame)
                .is_err()
        );
        for config in [
            CameraConfig {
                width: 0,
                ..Default::default()
            },
            CameraConfig {
                height: 0,
                ..Default::default()
            },
            CameraConfig {
                hfov_deg: 0.0,
                ..Default::default()
            },
            CameraConfig {
                hfov_deg: 180.0,
                ..Default::default()
            },
            CameraConfig {
                hfov_deg: f32::NAN,
                ..Default::default()
            },
            CameraConfig {
                height_m: 3.0,
                ..Default::default()
            },
            CameraConfig {
                max_depth: -1.0,
                ..Default::default()
            },
            CameraConfig {
                noise: Some(CameraNoise {
                    rgb_std: -1.0,
                    depth_std: 0.0,
                }),
                ..Default::default()
            },
        ] {
            assert!(
                matches!(
                    Camera::new(&scene, config),
                    Err(WorldError::InvalidConfig { .. })
                ),
                "{config:?}"
            );
        }
        // Non-square images and other fields of view work.
        let wide = Camera::new(
            &scene,
            CameraConfig {
                width: 160,
                height: 90,
                hfov_deg: 120.0,
                ..Default::default()
            },
        )
        .unwrap();
        let f = wide.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        assert_eq!(f.rgb.len(), 160 * 90 * 3);
        assert!((f.depth_at(80, 45) - 2.95).abs() < 0.01);
        // Odd sizes (a horizon row), poses inside a wall or outside the scene: no panic,
        // finite depth within range.
        let odd = Camera::new(
            &scene,
            CameraConfig {
                width: 33,
                height: 17,
                hfov_deg: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        for pose in [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(3.0, 0.0, 0.4),
            Pose2::new(50.0, -30.0, 2.0),
        ] {
            for cam in [&odd, &cam] {
                let f = cam.render(pose).unwrap();
                assert!(f.depth.iter().all(|d| (0.0..=10.0).contains(d)), "{pose:?}");
            }
        }
    }

    #[test]
    fn camera_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<Camera>();
        check::<RgbdFrame>();
    }
}
