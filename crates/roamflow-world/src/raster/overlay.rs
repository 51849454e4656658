//! What goes on the map: the navmesh, paths, driven poses, the robot, predicted
//! trajectories and markers; coordinates, the picture and its PNG.

use std::path::Path;

use image::RgbImage;

use super::map::TopDown;
use super::palette::{contrast, darken};
use crate::error::Result;
use crate::math::{Pose2, Vec2};
use crate::navmesh::NavMesh;

impl TopDown {
    /// The picture.
    pub fn image(&self) -> &RgbImage {
        &self.image
    }

    /// The picture, by value.
    pub fn into_image(self) -> RgbImage {
        self.image
    }

    /// Pixels per metre actually used.
    pub fn pixels_per_metre(&self) -> f32 {
        self.ppm
    }

    /// Continuous pixel coordinates (x right, y down; pixel `(i, j)` covers
    /// `[i, i + 1) x [j, j + 1)`) of a world point.
    pub fn world_to_pixel(&self, p: Vec2) -> Vec2 {
        Vec2::new(
            (p.x - self.origin.x) * self.ppm,
            (self.origin.y - p.y) * self.ppm,
        )
    }

    /// The world point at continuous pixel coordinates `q`.
    pub fn pixel_to_world(&self, q: Vec2) -> Vec2 {
        Vec2::new(
            self.origin.x + q.x / self.ppm,
            self.origin.y - q.y / self.ppm,
        )
    }

    /// The colour of the pixel under a world point, if inside the image.
    pub fn color_at(&self, p: Vec2) -> Option<[u8; 3]> {
        let q = self.world_to_pixel(p);
        if q.x < 0.0 || q.y < 0.0 {
            return None;
        }
        let (x, y) = (q.x as u32, q.y as u32);
        (x < self.image.width() && y < self.image.height()).then(|| self.image.get_pixel(x, y).0)
    }

    /// The navmesh's triangles, filled translucent with their edges drawn.
    pub fn draw_navmesh(&mut self, navmesh: &NavMesh, color: [u8; 3]) {
        for t in navmesh.triangles() {
            let q = t.map(|p| self.world_to_pixel(p));
            self.fill_triangle(q, color, 0.3);
        }
        for t in navmesh.triangles() {
            for k in 0..3 {
                self.stroke_world_segment(t[k], t[(k + 1) % 3], 1.0, color, 0.6, false);
            }
        }
    }

    /// A polyline through world points, `width_px` pixels wide.
    pub fn draw_path(&mut self, points: &[Vec2], color: [u8; 3], width_px: f32) {
        if let [p] = points {
            self.fill_disc(self.world_to_pixel(*p), width_px * 0.5, color, 1.0);
        }
        for pair in points.windows(2) {
            self.stroke_world_segment(pair[0], pair[1], width_px, color, 1.0, true);
        }
    }

    /// The positions of a sequence of poses as a polyline (a driven trajectory).
    pub fn draw_poses(&mut self, poses: &[Pose2], color: [u8; 3]) {
        for pair in poses.windows(2) {
            self.stroke_world_segment(
                pair[0].position(),
                pair[1].position(),
                2.0,
                color,
                1.0,
                true,
            );
        }
        if let Some(last) = poses.last() {
            self.fill_disc(self.world_to_pixel(last.position()), 2.0, color, 1.0);
        }
    }

    /// The robot: a disc of `radius` metres with an outline and a tick along its heading.
    pub fn draw_robot(&mut self, pose: Pose2, radius: f32, color: [u8; 3]) {
        let c = self.world_to_pixel(pose.position());
        let r = (radius * self.ppm).max(3.0);
        self.fill_disc(c, r, color, 0.85);
        self.stroke_ring(c, r, 1.2, darken(color, 0.4));
        let tip = self.world_to_pixel(pose.position() + pose.heading() * (r / self.ppm));
        self.stroke_segment(
            c,
            tip,
            (r * 0.25).clamp(1.5, 4.0),
            contrast(color),
            1.0,
            true,
        );
    }

    /// A predicted trajectory: waypoints in the robot frame of `pose` (x forward, y left,
    /// metres), drawn in the world as a polyline from the robot with a dot at each
    /// waypoint.
    pub fn draw_trajectory(&mut self, pose: Pose2, local_waypoints: &[Vec2], color: [u8; 3]) {
        let mut prev = pose.position();
        for wp in local_waypoints {
            let p = pose.to_world(*wp);
            self.stroke_world_segment(prev, p, 1.5, color, 0.9, true);
            prev = p;
        }
        for wp in local_waypoints {
            self.fill_disc(self.world_to_pixel(pose.to_world(*wp)), 2.0, color, 1.0);
        }
    }

    /// A marker (a goal, a start): a dot with a dark rim.
    pub fn draw_marker(&mut self, p: Vec2, color: [u8; 3]) {
        let c = self.world_to_pixel(p);
        self.fill_disc(c, 6.0, darken(color, 0.3), 1.0);
        self.fill_disc(c, 4.5, color, 1.0);
    }

    /// Writes the picture as a PNG file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::camera::save_png(path.as_ref(), &self.image)
    }
}
