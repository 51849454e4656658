//! Scenes by hand: a builder for the walls, boxes and cylinders of a test or a demo,
//! instead of spelling out every [`Scene`] field.
//!
//! ```
//! use roamflow_world::{Material, Scene, Vec2, World, WorldConfig};
//!
//! // A 4 x 3 m room with a box and a column in it.
//! let scene = Scene::builder("room", (4.0, 3.0))
//!     .material(Material::plain("plaster", [200, 200, 200]))
//!     .boundary_walls()
//!     .boxed((1.0, 1.5), (0.3, 0.2), 0.0)
//!     .cylinder((3.0, 1.0), 0.15)
//!     .build()?;
//! assert_eq!((scene.walls.len(), scene.obstacles.len()), (4, 2));
//! let world = World::new(scene, WorldConfig::default())?;
//! let (a, b) = (Vec2::new(0.5, 0.5), Vec2::new(3.5, 2.5));
//! assert!(world.geodesic_distance(a, b).is_some());
//! # Ok::<(), roamflow_world::WorldError>(())
//! ```

use crate::error::Result;
use crate::math::Vec2;
use crate::scene::{
    Bounds, Footprint, Material, Obstacle, Pattern, SCENE_FORMAT_VERSION, Scene, Wall,
};

/// Wall thickness the builder uses, metres.
pub const BUILDER_WALL_THICKNESS: f32 = 0.1;
/// Obstacle height the builder uses, metres.
pub const BUILDER_OBSTACLE_HEIGHT: f32 = 0.8;

impl Material {
    /// A plain material of one colour (the accent a shade darker).
    pub fn plain(name: impl Into<String>, color: [u8; 3]) -> Self {
        Self {
            name: name.into(),
            color,
            accent: color.map(|c| (f32::from(c) * 0.75) as u8),
            pattern: Pattern::Plain,
        }
    }
}

impl Scene {
    /// A builder for a scene whose outline is `[0, w] x [0, h]` metres.
    pub fn builder(name: impl Into<String>, size: (f32, f32)) -> SceneBuilder {
        SceneBuilder::new(name, size)
    }
}

/// Builds a [`Scene`] item by item (see the module docs). Walls and obstacles take the
/// current material ([`SceneBuilder::use_material`]; the first added by default), walls
/// are [`BUILDER_WALL_THICKNESS`] thick and obstacles [`BUILDER_OBSTACLE_HEIGHT`] high.
/// Without a material, [`SceneBuilder::build`] adds a plain grey one.
#[derive(Clone, Debug)]
pub struct SceneBuilder {
    scene: Scene,
    current: usize,
}

impl SceneBuilder {
    fn new(name: impl Into<String>, size: (f32, f32)) -> Self {
        Self {
            scene: Scene {
                format_version: SCENE_FORMAT_VERSION,
                name: name.into(),
                family: None,
                seed: None,
                bounds: Bounds {
                    min: Vec2::ZERO,
                    max: Vec2::new(size.0, size.1),
                },
                wall_height: 2.5,
                materials: Vec::new(),
                ceiling_material: 0,
                default_floor_material: 0,
                walls: Vec::new(),
                obstacles: Vec::new(),
                rooms: Vec::new(),
                doors: Vec::new(),
                posters: Vec::new(),
            },
            current: 0,
        }
    }

    /// Moves the outline to `[min, max]` (the builder starts at the origin).
    pub fn bounds(mut self, min: (f32, f32), max: (f32, f32)) -> Self {
        self.scene.bounds = Bounds {
            min: Vec2::new(min.0, min.1),
            max: Vec2::new(max.0, max.1),
        };
        self
    }

    /// Wall and ceiling height, metres (default 2.5).
    pub fn wall_height(mut self, height: f32) -> Self {
        self.scene.wall_height = height;
        self
    }

    /// Adds a material (its index is the number added before it).
    pub fn material(mut self, material: Material) -> Self {
        self.scene.materials.push(material);
        self
    }

    /// The material index later walls and obstacles take.
    pub fn use_material(mut self, index: usize) -> Self {
        self.current = index;
        self
    }

    /// The ceiling's and the default floor's materials.
    pub fn ceiling_and_floor(mut self, ceiling: usize, floor: usize) -> Self {
        self.scene.ceiling_material = ceiling;
        self.scene.default_floor_material = floor;
        self
    }

    /// A wall along the centre line `a`–`b`.
    pub fn wall(mut self, a: (f32, f32), b: (f32, f32)) -> Self {
        self.scene.walls.push(Wall {
            a: Vec2::new(a.0, a.1),
            b: Vec2::new(b.0, b.1),
            thickness: BUILDER_WALL_THICKNESS,
            material: self.current,
            cap_material: None,
        });
        self
    }

    /// Walls along the four sides of the outline.
    pub fn boundary_walls(self) -> Self {
        let (lo, hi) = (self.scene.bounds.min, self.scene.bounds.max);
        let corners = [(lo.x, lo.y), (hi.x, lo.y), (hi.x, hi.y), (lo.x, hi.y)];
        (0..4).fold(self, |b, k| b.wall(corners[k], corners[(k + 1) % 4]))
    }

    /// A box of half extents `half` at `center`, turned by `yaw` radians.
    pub fn boxed(mut self, center: (f32, f32), half: (f32, f32), yaw: f32) -> Self {
        self.scene.obstacles.push(Obstacle {
            kind: "box".into(),
            footprint: Footprint::Box {
                center: Vec2::new(center.0, center.1),
                half_extents: Vec2::new(half.0, half.1),
                yaw,
            },
            height: BUILDER_OBSTACLE_HEIGHT,
            material: self.current,
        });
        self
    }

    /// A cylinder of `radius` at `center`.
    pub fn cylinder(mut self, center: (f32, f32), radius: f32) -> Self {
        self.scene.obstacles.push(Obstacle {
            kind: "cylinder".into(),
            footprint: Footprint::Cylinder {
                center: Vec2::new(center.0, center.1),
                radius,
            },
            height: BUILDER_OBSTACLE_HEIGHT,
            material: self.current,
        });
        self
    }

    /// The scene, checked ([`Scene::validate`]): bad coordinates, sizes or material
    /// indices are errors.
    pub fn build(mut self) -> Result<Scene> {
        if self.scene.materials.is_empty() {
            self.scene
                .materials
                .push(Material::plain("plaster", [200, 200, 200]));
        }
        self.scene.validate()?;
        Ok(self.scene)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_items_are_errors_that_name_them() {
        let err = Scene::builder("bad", (4.0, 3.0))
            .wall((0.0, 0.0), (f32::NAN, 1.0))
            .build()
            .unwrap_err();
        assert!(err.to_string().contains("walls[0]"), "{err}");
        let err = Scene::builder("bad", (4.0, 3.0))
            .use_material(3)
            .cylinder((1.0, 1.0), 0.2)
            .build()
            .unwrap_err();
        assert!(err.to_string().contains("material"), "{err}");
        let scene = Scene::builder("ok", (4.0, 3.0))
            .boundary_walls()
            .build()
            .unwrap();
        assert_eq!(scene.materials.len(), 1);
        assert_eq!(scene.walls[1].a, Vec2::new(4.0, 0.0));
    }
}
