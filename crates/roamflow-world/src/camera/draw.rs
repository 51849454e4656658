//! Drawing into one image column: the side face (with posters) and top face of a hit,
//! then the floor and ceiling in the rows no solid took.

use super::frame::RgbdFrame;
use super::prepare::Camera;
use super::prism::{Hit, Shape};
use super::shading::{TOP_SHADE, face_shade, fixed, fog, put};
use crate::math::Vec2;

impl Camera {
    /// Draws the side face (and the top, for a low solid) of one hit into column `i`,
    /// in the rows nothing nearer has taken.
    pub(super) fn draw_hit(
        &self,
        origin: Vec2,
        dir: Vec2,
        i: usize,
        hit: &Hit,
        frame: &mut RgbdFrame,
    ) {
        let prism = &self.prisms[hit.prism as usize];
        let w = self.config.width;
        let h = self.config.height;
        let h_cam = self.config.height_m;
        let cy = h as f32 * 0.5;
        let z = hit.t0;
        let k = z * self.inv_focal; // metres of height per row at depth z

        // Surface coordinate along the face, outward normal, material, poster.
        let p = origin + dir * z;
        let (u, normal, material, poster) = match prism.shape {
            Shape::Rect { center, axis, half } => {
                let ay = axis.perp();
                let rel = p - center;
                let (lx, ly) = (rel.dot(axis), rel.dot(ay));
                // u grows to the right of a viewer facing the face.
                match hit.face {
                    0 => (ly + half.y, axis, prism.cap_material, None),
                    1 => (half.y - ly, -axis, prism.cap_material, None),
                    f => {
                        let side = if f == 2 { 1.0 } else { -1.0 };
                        let u = if f == 2 { half.x - lx } else { lx + half.x };
                        let poster = self.posters
                            [prism.posters.0 as usize..prism.posters.1 as usize]
                            .iter()
                            .find(|q| q.side == side && (lx - q.along).abs() <= q.half_width)
                            .map(|q| {
                                // Poster coordinates, also growing to the viewer's right.
                                let pu = if f == 2 {
                                    q.along + q.half_width - lx
                                } else {
                                    lx - (q.along - q.half_width)
                                };
                                (q, pu)
                            });
                        (u, ay * side, prism.material, poster)
                    }
                }
            }
            Shape::Disc { center, radius } => {
                let n = (p - center) / radius;
                (n.y.atan2(n.x) * radius, n, prism.material, None)
            }
        };
        let shade = fixed(face_shade(normal) * fog(z));
        let tex = &self.textures[material];
        let tx = tex.x_wrap(u);
        let depth = z.min(self.config.max_depth);

        // Rows of the side face: height v = h_cam - dy * k in [0, height].
        let top_dy = (h_cam - prism.height) / k;
        let bottom_dy = h_cam / k;
        let j0 = row_ceil(top_dy + cy - 0.5, h);
        let j1 = row_ceil(bottom_dy + cy - 0.5 + 1e-6, h); // exclusive
        let rgb = &mut frame.rgb;
        let dbuf = &mut frame.depth;
        for j in j0..j1 {
            let px = j * w + i;
            if dbuf[px] >= 0.0 {
                continue;
            }
            let v = h_cam - self.row_dy[j] * k;
            let t = match poster {
                Some((q, pu)) if v >= q.bottom && v <= q.top => {
                    self.poster_textures[q.texture].clamped(pu, v - q.bottom)
                }
                _ => tex.at_wrap(tx, v),
            };
            put(rgb, px * 3, t, shade);
            dbuf[px] = depth;
        }

        // The top face of a low solid, seen from above: rows between the far and the
        // near edge of the top at height `prism.height`.
        let drop = h_cam - prism.height;
        if !prism.full && drop > 0.0 {
            let far_dy = drop / (hit.t1 * self.inv_focal);
            let jt = row_ceil(far_dy + cy - 0.5, h).min(j0);
            let dz = drop * self.focal;
            for j in jt..j0 {
                let px = j * w + i;
                if dbuf[px] >= 0.0 {
                    continue;
                }
                let zt = dz * self.row_inv_dy[j];
                let q = origin + dir * zt;
                put(rgb, px * 3, tex.wrap(q.x, q.y), fixed(TOP_SHADE * fog(zt)));
                dbuf[px] = zt.min(self.config.max_depth);
            }
        }
    }

    /// Fills the rows of column `i` that no solid took with floor or ceiling.
    pub(super) fn draw_planes(&self, origin: Vec2, dir: Vec2, i: usize, frame: &mut RgbdFrame) {
        let w = self.config.width;
        let max_depth = self.config.max_depth;
        let ceiling = &self.textures[self.ceiling_material];
        let rgb = &mut frame.rgb;
        let dbuf = &mut frame.depth;
        for j in 0..self.config.height {
            let px = j * w + i;
            if dbuf[px] >= 0.0 {
                continue;
            }
            let z = self.row_plane_z[j];
            if z <= 0.0 {
                // The horizon row of an odd-height image: nothing at finite depth.
                put(rgb, px * 3, [0; 4], 0);
                dbuf[px] = 0.0;
                continue;
            }
            let q = origin + dir * z;
            let tex = if self.row_dy[j] > 0.0 {
                &self.textures[self.floor.material(q)]
            } else {
                ceiling
            };
            put(rgb, px * 3, tex.wrap(q.x, q.y), self.row_plane_shade[j]);
            dbuf[px] = z.min(max_depth);
        }
    }
}

/// The first row index `>= x`, clamped to `[0, h]`.
#[inline(always)]
fn row_ceil(x: f32, h: usize) -> usize {
    if x <= 0.0 {
        0
    } else if x >= h as f32 {
        h
    } else {
        let i = x as usize;
        if (i as f32) < x { i + 1 } else { i }
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{camera, hall, hall_with_wall, mean_color, wall_ahead};
    use crate::math::{Pose2, Vec2};
    use crate::scene::{Footprint, Obstacle, Poster, Room};

    #[test]
    fn low_obstacle_shows_wall_above_it_and_its_top_face() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(4.0, 0));
        scene.obstacles.push(Obstacle {
            kind: "table".into(),
            footprint: Footprint::Box {
                center: Vec2::new(2.0, 0.0),
                half_extents: Vec2::new(0.3, 0.4),
                yaw: 0.0,
            },
            height: 0.75,
            material: 4,
        });
        let cam = camera(&scene);
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        let f = cam.focal_length();
        let x = frame.width / 2;
        let near = 1.7; // front face of the box
        let far = 2.3; // back edge of its top
        let wall = 3.95;
        // Rows: the box front face spans heights 0..0.75 at z = 1.7.
        let row_at = |z: f32, v: f32| 48.0 + (1.25 - v) * f / z;
        let front_top = row_at(near, 0.75);
        let front_bottom = row_at(near, 0.0);
        let top_far = row_at(far, 0.75);
        let wall_top = row_at(wall, 2.5);
        let mut saw = [false; 3];
        for y in 0..frame.height {
            let yc = y as f32 + 0.5;
            let d = frame.depth_at(x, y);
            if yc > front_top + 0.5 && yc < front_bottom - 0.5 {
                assert!((d - near).abs() < 0.01, "row {y}: box front, depth {d}");
                saw[0] = true;
            } else if yc > top_far + 0.5 && yc < front_top - 0.5 {
                assert!(
                    d > near - 0.01 && d < far + 0.01,
                    "row {y}: box top, depth {d}"
                );
                saw[1] = true;
            } else if yc > wall_top + 0.5 && yc < top_far - 0.5 {
                assert!(
                    (d - wall).abs() < 0.01,
                    "row {y}: wall above the box, depth {d}"
                );
                saw[2] = true;
            }
        }
        assert_eq!(saw, [true; 3]);
        // Columns beside the box see the wall down to the floor line.
        let side = frame.depth_at(5, 60);
        assert!((side - wall).abs() < 0.02, "{side}");
        // The box's front face is blue, the wall above it is plaster.
        let front = frame.pixel(x, 70);
        let above = frame.pixel(x, 40);
        assert!(front[2] > front[0] + 40, "{front:?}");
        assert!(
            above[0] > 80 && above[0].abs_diff(above[2]) < 15,
            "{above:?}"
        );
    }

    #[test]
    fn posters_rooms_and_caps_are_drawn() {
        let mut scene = hall();
        let mut w = wall_ahead(3.0, 0);
        w.cap_material = Some(4);
        scene.walls.push(w);
        scene.posters.push(Poster {
            wall: 0,
            center: Vec2::new(3.0, 0.0),
            normal: Vec2::new(-1.0, 0.0),
            width: 1.0,
            bottom: 1.0,
            top: 1.8,
            material: 5,
        });
        // A tiled room on the left half of the floor.
        scene.rooms.push(Room {
            name: "left".into(),
            polygon: vec![
                Vec2::new(-10.0, 0.0),
                Vec2::new(10.0, 0.0),
                Vec2::new(10.0, 10.0),
                Vec2::new(-10.0, 10.0),
            ],
            floor_material: 6,
        });
        let cam = camera(&scene);
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        let plain = hall_with_wall();
        let base = plain.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        // The poster (1 m wide at 2.95 m: columns 48 +- 16) changes the wall centre.
        let diff = |x: usize, y: usize| {
            let (p, q) = (frame.pixel(x, y), base.pixel(x, y));
            (0..3)
                .map(|c| (p[c] as i32 - q[c] as i32).abs())
                .sum::<i32>()
        };
        // Height 1.4 m at z = 2.95 is row 48 - 0.15 * 48 / 2.95 = 45.6.
        assert!((40..56).any(|x| diff(x, 45) > 30));
        // Outside the poster the wall is unchanged.
        assert_eq!(diff(5, 45), 0);
        // Floor: left half (y > 0, image left) tiled, right half oak.
        let left = mean_color(&frame, 0, 30, 85, 96);
        let right = mean_color(&frame, 66, 96, 85, 96);
        assert!((left[2] - right[2]).abs() > 30.0, "{left:?} {right:?}");
        // The wall's end faces use the cap material: look at the end at y = 8.
        let frame = cam
            .render(Pose2::new(3.0, 9.5, -std::f32::consts::FRAC_PI_2))
            .unwrap();
        let c = frame.pixel(48, 48);
        assert!((frame.depth_at(48, 48) - 1.45).abs() < 0.01);
        assert!(c[2] > c[0] + 40, "{c:?}");
    }
}
