//! Builds the renderable [`Scene`] from a [`WorldDescription`]: corridor walls from offset
//! polylines (mitred corners), wall items laid out along each wall without overlaps (repeated
//! poster sequences first, then doors, notice boards and posters at random), streets with
//! building rows, trees, parked cars and lamps, moving occluders, and the AprilTags placed by
//! casting rays from the route to the nearest wall (sideways every `spacing_m`, and ahead at
//! each turn). Everything random comes from one seed.

use nalgebra::{Point3, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use reloc_pdr_core::Result;

use super::scene::{box_quads, Lamp, MovingBox, Prim, Quad, Scene, Sphere};
use super::tags::{tag_texture, PlacedTag};
use super::texture::{self, material_texture, Texture};
use super::world::{Corridor, MaterialSpec, OccluderKind, Side, Street, WorldDescription};

/// Gap kept between wall items and corridor corners, metres (beyond the half width).
const CORNER_MARGIN_M: f64 = 0.4;
/// Offset of wall items in front of the wall (posters, doors), metres.
const ITEM_OFFSET_M: f64 = 0.002;
/// Offset of tags in front of the wall (on top of posters), metres.
const TAG_OFFSET_M: f64 = 0.004;
/// Person box: along the motion, across, height (metres).
const PERSON_SIZE: [f64; 3] = [0.3, 0.5, 1.75];
/// Car box: length, width, height (metres).
const CAR_SIZE: [f64; 3] = [4.2, 1.8, 1.5];
/// Ratio of lamp intensity to the irradiance where its range ends.
const LAMP_CUTOFF: f64 = 0.03;
/// Buildings of a street row stop this far from the ends of each leg, metres (on the inside
/// of a turn the rows of two legs then meet, on the outside they leave an open corner).
const BUILDING_CORNER_MARGIN_M: f64 = 2.0;
/// Least free space between a street item and the facade behind it, metres.
const FACADE_CLEARANCE_M: f64 = 0.5;

/// The built world: scene plus the surveyed tags.
#[derive(Debug, Clone)]
pub struct BuiltWorld {
    /// Renderable scene.
    pub scene: Scene,
    /// AprilTags placed in the world.
    pub tags: Vec<PlacedTag>,
}

struct Builder {
    prims: Vec<Prim>,
    textures: Vec<Texture>,
    lamps: Vec<Lamp>,
    rng: ChaCha8Rng,
    night: bool,
}

impl Builder {
    fn texture(&mut self, t: Texture) -> u32 {
        self.textures.push(t);
        (self.textures.len() - 1) as u32
    }

    fn material(&mut self, m: &MaterialSpec) -> u32 {
        let seed = self.rng.random();
        let night = self.night;
        self.texture(material_texture(m, seed, night))
    }

    fn quad(&mut self, mut q: Quad, random_offset: bool) {
        if random_offset {
            q.uv_offset = [
                self.rng.random_range(0.0..50.0),
                self.rng.random_range(0.0..50.0),
            ];
        }
        self.prims.push(Prim::Quad(q));
    }

    fn boxed(&mut self, center: [f64; 2], size: [f64; 3], yaw: f64, bottom: f64, tex: u32) {
        for q in box_quads(center, size, yaw, bottom, tex) {
            self.quad(q, true);
        }
    }

    fn lamp(&mut self, position: Point3<f64>, intensity: f64) {
        let radius = (intensity / LAMP_CUTOFF).sqrt();
        self.lamps.push(Lamp {
            position,
            intensity,
            radius,
        });
    }
}

/// Segments of a path: (start, unit direction, length, arc length at start).
fn segments(path: &[[f64; 2]], closed: bool) -> Vec<(Vector2<f64>, Vector2<f64>, f64, f64)> {
    let mut pts: Vec<Vector2<f64>> = path.iter().map(|p| Vector2::new(p[0], p[1])).collect();
    if closed && pts.len() > 2 && (pts[0] - pts[pts.len() - 1]).norm() > 1e-9 {
        pts.push(pts[0]);
    }
    let mut out = Vec::new();
    let mut s = 0.0;
    for w in pts.windows(2) {
        let d = w[1] - w[0];
        let len = d.norm();
        if len > 1e-9 {
            out.push((w[0], d / len, len, s));
            s += len;
        }
    }
    out
}

fn left_of(d: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-d.y, d.x)
}

/// The polyline offset by `offset` to the left, with mitred joints.
fn offset_polyline(path: &[[f64; 2]], closed: bool, offset: f64) -> Vec<Vector2<f64>> {
    let segs = segments(path, closed);
    let n = segs.len();
    let joint = |a: usize, b: usize, p: Vector2<f64>| {
        let (na, nb) = (left_of(segs[a].1), left_of(segs[b].1));
        p + (na + nb) * (offset / (1.0 + na.dot(&nb)).max(0.2))
    };
    let mut out = Vec::with_capacity(n + 1);
    for i in 0..=n {
        let p = if i < n {
            segs[i].0
        } else {
            segs[n - 1].0 + segs[n - 1].1 * segs[n - 1].2
        };
        let q = if closed {
            joint((i + n - 1) % n, i % n, p)
        } else if i == 0 {
            p + left_of(segs[0].1) * offset
        } else if i == n {
            p + left_of(segs[n - 1].1) * offset
        } else {
            joint(i - 1, i, p)
        };
        out.push(q);
    }
    out
}

/// A vertical quad on a wall: centred at `center` (xy) with the viewer facing `into_wall`.
fn wall_item(
    center: Vector2<f64>,
    into_wall: Vector2<f64>,
    width: f64,
    bottom: f64,
    height: f64,
    tex: u32,
) -> Quad {
    let right = Vector3::new(into_wall.y, -into_wall.x, 0.0);
    let origin = Point3::new(center.x, center.y, bottom) - right * (width / 2.0);
    Quad::new(origin, right * width, Vector3::z() * height, tex)
}

/// Occupied intervals of arc length on one wall side of one segment.
type Reserved = Vec<(f64, f64)>;

fn free(reserved: &Reserved, a: f64, b: f64) -> bool {
    reserved.iter().all(|&(x, y)| b <= x || a >= y)
}

fn build_corridor(b: &mut Builder, c: &Corridor, ci: usize, world: &WorldDescription) {
    let half = c.width_m / 2.0;
    let wall_tex = b.material(&c.wall);
    let panel_tex = b.texture(texture::emissive([1.0, 1.0, 0.95]));
    for side in [1.0, -1.0] {
        let line = offset_polyline(&c.path, c.closed, side * half);
        for w in line.windows(2) {
            let (p0, p1) = (w[0], w[1]);
            // Normal towards the corridor centre: right of the left wall, left of the right.
            let edge = Vector3::new(p1.x - p0.x, p1.y - p0.y, 0.0);
            let (origin, e) = if side > 0.0 {
                (Point3::new(p1.x, p1.y, 0.0), -edge)
            } else {
                (Point3::new(p0.x, p0.y, 0.0), edge)
            };
            b.quad(
                Quad::new(origin, e, Vector3::z() * c.height_m, wall_tex),
                true,
            );
        }
    }
    let segs = segments(&c.path, c.closed);
    if !c.closed {
        let (first, last) = (segs[0], segs[segs.len() - 1]);
        for (p, into) in [(first.0, -first.1), (last.0 + last.1 * last.2, last.1)] {
            b.quad(
                wall_item(p, into, c.width_m, 0.0, c.height_m, wall_tex),
                true,
            );
        }
    }
    let margin = half + CORNER_MARGIN_M;
    let mut reserved: Vec<[Reserved; 2]> = vec![[Vec::new(), Vec::new()]; segs.len()];
    let side_index = |s: Side| if s == Side::Left { 0 } else { 1 };
    let into_wall = |d: Vector2<f64>, side: usize| if side == 0 { left_of(d) } else { -left_of(d) };
    // Repeated poster sequences: identical art, spacing and height at each start.
    for seq in world.poster_sequences.iter().filter(|s| s.corridor == ci) {
        let art: Vec<u32> = (0..seq.count)
            .map(|k| b.texture(texture::poster(seq.art_seed.wrapping_add(k as u64), 0.7)))
            .collect();
        for &start in &seq.starts_m {
            for (k, &tex) in art.iter().enumerate() {
                let s = start + k as f64 * seq.spacing_m;
                if let Some((si, seg)) = segs
                    .iter()
                    .enumerate()
                    .find(|(_, g)| s >= g.3 && s < g.3 + g.2)
                {
                    let side = side_index(seq.side);
                    let into = into_wall(seg.1, side);
                    let centre = seg.0 + seg.1 * (s - seg.3) + into * (half - ITEM_OFFSET_M);
                    b.quad(wall_item(centre, into, 0.6, 1.0, 0.85, tex), false);
                    reserved[si][side].push((s - 0.6, s + 0.6));
                }
            }
        }
    }
    // Random doors, notice boards and posters along each wall.
    let kinds = [
        (c.door_spacing_m, 0.95, 0.0, 2.05),
        (c.notice_board_spacing_m, 1.4, 0.9, 1.0),
        (c.poster_spacing_m, 0.6, 1.0, 0.85),
    ];
    let door_color = [0.55, 0.38, 0.22];
    for (seg, reserved) in segs.iter().zip(reserved.iter_mut()) {
        for (side, reserved) in reserved.iter_mut().enumerate() {
            let into = into_wall(seg.1, side);
            for (kind, &(spacing, width, bottom, height)) in kinds.iter().enumerate() {
                if spacing <= 0.0 {
                    continue;
                }
                let mut s = seg.3 + margin + b.rng.random_range(0.0..spacing);
                while s + width / 2.0 < seg.3 + seg.2 - margin {
                    let (a, e) = (s - width / 2.0 - 0.2, s + width / 2.0 + 0.2);
                    if s - width / 2.0 > seg.3 + margin && free(reserved, a, e) {
                        let seed: u64 = b.rng.random();
                        let tex = match kind {
                            0 => b.texture(texture::door(seed, door_color)),
                            1 => b.texture(texture::notice_board(seed, width / height)),
                            _ => b.texture(texture::poster(seed, width / height)),
                        };
                        let centre = seg.0 + seg.1 * (s - seg.3) + into * (half - ITEM_OFFSET_M);
                        b.quad(wall_item(centre, into, width, bottom, height, tex), false);
                        reserved.push((a, e));
                    }
                    s += spacing * b.rng.random_range(0.6..1.4);
                }
            }
        }
        // Ceiling light panels and their lamps along the centre line.
        if c.lamp_spacing_m > 0.0 {
            let mut s = c.lamp_spacing_m / 2.0;
            while s < seg.2 {
                let p = seg.0 + seg.1 * s;
                let z = c.height_m - 0.003;
                let e1 = Vector3::new(seg.1.x, seg.1.y, 0.0) * 1.2;
                let e2 = Vector3::new(-seg.1.y, seg.1.x, 0.0) * 0.6;
                let origin = Point3::new(p.x, p.y, z) - e1 / 2.0 - e2 / 2.0;
                b.quad(Quad::new(origin, e2, e1, panel_tex), false);
                b.lamp(Point3::new(p.x, p.y, c.height_m - 0.3), c.lamp_intensity);
                s += c.lamp_spacing_m;
            }
        }
    }
}

fn build_street(b: &mut Builder, st: &Street) {
    let facades: Vec<u32> = st.facades.iter().map(|m| b.material(m)).collect();
    let bark = b.texture(texture::bark(1, [0.25, 0.18, 0.12], [0.4, 0.3, 0.2]));
    let leaves = b.material(&MaterialSpec::Foliage {
        color: [0.2, 0.38, 0.15],
    });
    let glass = b.material(&MaterialSpec::Paint {
        color: [0.08, 0.1, 0.12],
    });
    let pole = b.texture(texture::bark(2, [0.2, 0.2, 0.22], [0.3, 0.3, 0.32]));
    let head = b.texture(texture::emissive([1.0, 0.9, 0.7]));
    let segs = segments(&st.path, st.closed);
    for seg in &segs {
        let yaw = seg.1.y.atan2(seg.1.x);
        for (side, facade_m) in [(1.0, st.left_facade_m), (-1.0, st.right_facade_m)] {
            let n = left_of(seg.1) * side;
            let margin = BUILDING_CORNER_MARGIN_M;
            let mut s = margin;
            while s < seg.2 - margin {
                let len = b
                    .rng
                    .random_range(st.building_length_m[0]..=st.building_length_m[1])
                    .min(seg.2 - margin - s);
                if len < st.building_length_m[0] * 0.5 {
                    break;
                }
                let height = b
                    .rng
                    .random_range(st.building_height_m[0]..=st.building_height_m[1]);
                let c =
                    seg.0 + seg.1 * (s + len / 2.0) + n * (facade_m + st.building_depth_m / 2.0);
                let tex = facades[b.rng.random_range(0..facades.len())];
                b.boxed(
                    [c.x, c.y],
                    [len, st.building_depth_m, height],
                    yaw,
                    0.0,
                    tex,
                );
                s += len + b.rng.random_range(0.0..3.0);
            }
            for (spacing, kind) in [
                (st.tree_spacing_m, 0),
                (st.parked_car_spacing_m, 1),
                (st.lamp_spacing_m, 2),
            ] {
                if spacing <= 0.0 || (kind == 2 && side < 0.0) {
                    continue;
                }
                let offset = match kind {
                    0 => st.tree_offset_m,
                    1 => st.parked_car_offset_m,
                    _ => st.tree_offset_m * 0.8,
                };
                if offset > facade_m - FACADE_CLEARANCE_M {
                    continue;
                }
                let mut s = b.rng.random_range(0.0..spacing) + 2.0;
                while s < seg.2 - 2.0 {
                    let p = seg.0 + seg.1 * s + n * offset;
                    match kind {
                        0 => {
                            let trunk = b.rng.random_range(2.0..3.0);
                            let r = b.rng.random_range(1.2..2.0);
                            b.boxed([p.x, p.y], [0.3, 0.3, trunk], yaw, 0.0, bark);
                            b.prims.push(Prim::Sphere(Sphere {
                                center: Point3::new(p.x, p.y, trunk + r * 0.8),
                                radius: r,
                                texture: leaves,
                            }));
                        }
                        1 => {
                            let color = [
                                b.rng.random_range(0.1..0.8),
                                b.rng.random_range(0.1..0.8),
                                b.rng.random_range(0.1..0.8),
                            ];
                            let paint = b.material(&MaterialSpec::Paint { color });
                            b.boxed([p.x, p.y], [4.2, 1.8, 0.8], yaw, 0.25, paint);
                            b.boxed([p.x, p.y], [2.2, 1.6, 0.55], yaw, 1.05, glass);
                        }
                        _ => {
                            b.boxed([p.x, p.y], [0.15, 0.15, 5.0], yaw, 0.0, pole);
                            b.boxed([p.x, p.y], [0.5, 0.3, 0.15], yaw, 5.0, head);
                            b.lamp(Point3::new(p.x, p.y, 4.9), st.lamp_intensity);
                        }
                    }
                    s += spacing * b.rng.random_range(0.7..1.3);
                }
            }
        }
    }
}

/// Builds the scene of `world` with randomness from `seed`.
pub fn build_world(world: &WorldDescription, seed: u64) -> Result<BuiltWorld> {
    let night = world.lighting.ambient < 0.2;
    let mut b = Builder {
        prims: Vec::new(),
        textures: Vec::new(),
        lamps: Vec::new(),
        rng: ChaCha8Rng::seed_from_u64(seed),
        night,
    };
    let ground = b.material(&world.planes.ground);
    let ceiling = match (world.planes.ceiling_m, world.corridors.first()) {
        (Some(h), Some(c)) => Some((h, b.material(&c.ceiling))),
        (Some(h), None) => Some((h, b.material(&world.planes.ground))),
        _ => None,
    };
    for (ci, c) in world.corridors.iter().enumerate() {
        build_corridor(&mut b, c, ci, world);
    }
    for st in &world.streets {
        build_street(&mut b, st);
    }
    for bx in &world.boxes {
        let tex = b.material(&bx.material);
        b.boxed(bx.center, bx.size, bx.yaw_deg.to_radians(), 0.0, tex);
    }
    let mut occluders = Vec::new();
    for o in &world.occluders {
        let base = if o.path.is_empty() {
            world.route.points()
        } else {
            o.path.clone()
        };
        let looped = o.path.is_empty() && world.route.is_loop();
        let path = if o.offset_m != 0.0 {
            offset_polyline(&base, false, o.offset_m)
                .iter()
                .map(|p| [p.x, p.y])
                .collect()
        } else {
            base
        };
        let vehicle = o.kind == OccluderKind::Vehicle;
        let skin_seed = b.rng.random();
        let texture = b.texture(texture::occluder_skin(skin_seed, vehicle));
        occluders.push(MovingBox {
            path,
            looped,
            speed_mps: o.speed_mps,
            start_m: o.start_m,
            size: if vehicle { CAR_SIZE } else { PERSON_SIZE },
            texture,
        });
    }
    let Builder {
        prims,
        textures,
        lamps,
        ..
    } = b;
    let walls_only = Scene::new(
        prims.clone(),
        textures.clone(),
        Vec::new(),
        Vec::new(),
        ground,
        ceiling,
    );
    let tags = place_tags(world, &walls_only);
    let mut prims = prims;
    let mut textures = textures;
    for t in &tags {
        textures.push(tag_texture(t.id)?);
        let (origin, r, u) = t.bitmap_quad();
        let q = Quad::new(origin, r, u, (textures.len() - 1) as u32);
        prims.push(Prim::Quad(q));
    }
    let scene = Scene::new(prims, textures, lamps, occluders, ground, ceiling);
    Ok(BuiltWorld { scene, tags })
}

/// Places tags: sideways from the route every `spacing_m` (alternating sides) and ahead at
/// each turn, on the first vertical surface within `max_wall_distance_m`.
fn place_tags(world: &WorldDescription, scene: &Scene) -> Vec<PlacedTag> {
    let layout = &world.tags;
    let segs = segments(&world.route.points(), false);
    let mut candidates: Vec<(Vector2<f64>, Vector2<f64>, bool)> = Vec::new();
    if layout.spacing_m > 0.0 {
        let mut left = true;
        for seg in &segs {
            let mut s = layout.spacing_m / 2.0;
            while s < seg.2 - 1.0 {
                let n = left_of(seg.1) * if left { 1.0 } else { -1.0 };
                candidates.push((seg.0 + seg.1 * s, n, true));
                left = !left;
                s += layout.spacing_m;
            }
        }
    }
    if layout.at_turns {
        for (i, seg) in segs.iter().enumerate() {
            let next = segs.get(i + 1).or(if world.route.is_loop() {
                segs.first()
            } else {
                None
            });
            if let Some(next) = next {
                if seg.1.dot(&next.1) < 0.7 {
                    candidates.push((seg.0 + seg.1 * seg.2, seg.1, false));
                }
            }
        }
    }
    let mut tags: Vec<PlacedTag> = Vec::new();
    for (p, dir, sideways) in candidates {
        let o = Point3::new(p.x, p.y, layout.height_m);
        let wall_hit = |dir: Vector2<f64>| {
            let d = Vector3::new(dir.x, dir.y, 0.0);
            scene
                .cast(&o, &d, layout.max_wall_distance_m, &[])
                .filter(|h| h.normal.z.abs() <= 0.1)
                .map(|h| (d, h))
        };
        // A sideways tag goes on the other side when there is no wall in range.
        let found = wall_hit(dir).or_else(|| if sideways { wall_hit(-dir) } else { None });
        let Some((d, hit)) = found else {
            continue;
        };
        // The surveyed centre is where the tag is drawn: on top of the wall and its posters.
        let center = o + d * hit.t + hit.normal * TAG_OFFSET_M;
        if tags.iter().any(|t| (t.center - center).norm() < 1.0) {
            continue;
        }
        let id = layout.first_id + tags.len() as u32;
        tags.push(PlacedTag::upright(id, layout.size_m, center, hit.normal));
    }
    tags
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_of_a_square_is_a_square() {
        let sq = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [0.0, 10.0],
            [0.0, 0.0],
        ];
        let inner = offset_polyline(&sq, true, 1.0);
        assert!(
            (inner[0] - Vector2::new(1.0, 1.0)).norm() < 1e-9,
            "{:?}",
            inner[0]
        );
        assert!(
            (inner[1] - Vector2::new(9.0, 1.0)).norm() < 1e-9,
            "{:?}",
            inner[1]
        );
        let outer = offset_polyline(&sq, true, -1.0);
        assert!((outer[2] - Vector2::new(11.0, 11.0)).norm() < 1e-9);
    }
}
