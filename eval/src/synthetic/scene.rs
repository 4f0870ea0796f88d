//! The renderable scene: textured quads and spheres in a uniform 2-D grid (the worlds are
//! 2.5-D: walls, facades and objects stand on the ground), an infinite ground plane and an
//! optional ceiling plane, point lamps, and moving box occluders evaluated at a given time.
//!
//! Ray casting walks the grid cells under the ray's horizontal projection (2-D DDA) and tests
//! the primitives listed in each cell; the nearest of the grid hit, the planes and the
//! occluders wins. Units: metres; ray parameter `t` is the distance along a unit direction.

use nalgebra::{Point3, Vector3};

use super::rounding::floor;
use super::texture::Texture;

/// Edge of a grid cell, metres.
const CELL_M: f64 = 2.0;
/// Padding of the grid around the scene bounds, metres.
const GRID_PAD_M: f64 = 1.0;
/// Smallest accepted hit distance (self-intersection guard), metres.
const MIN_T: f64 = 1e-4;

/// A rectangle: `origin + a u + b v` for `a` in [0, `u_len`], `b` in [0, `v_len`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quad {
    /// Corner at (a, b) = (0, 0).
    pub origin: Point3<f64>,
    /// Unit edge direction of texture u (right).
    pub u: Vector3<f64>,
    /// Unit edge direction of texture v (up), orthogonal to `u`.
    pub v: Vector3<f64>,
    /// Unit normal `u x v` (the visible side for one-sided surfaces; quads are two-sided).
    pub normal: Vector3<f64>,
    /// Extent along `u`, metres.
    pub u_len: f64,
    /// Extent along `v`, metres.
    pub v_len: f64,
    /// Texture index.
    pub texture: u32,
    /// Offset added to tiling texture coordinates, metres.
    pub uv_offset: [f64; 2],
}

impl Quad {
    /// A quad from its corner, two edge vectors (orthogonal) and texture.
    pub fn new(
        origin: Point3<f64>,
        edge_u: Vector3<f64>,
        edge_v: Vector3<f64>,
        texture: u32,
    ) -> Self {
        let (u_len, v_len) = (edge_u.norm(), edge_v.norm());
        let (u, v) = (edge_u / u_len, edge_v / v_len);
        Self {
            origin,
            u,
            v,
            normal: u.cross(&v),
            u_len,
            v_len,
            texture,
            uv_offset: [0.0, 0.0],
        }
    }

    /// Ray intersection closer than `t_max`: distance and surface coordinates (a, b), metres.
    fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<(f64, f64, f64)> {
        let denom = d.dot(&self.normal);
        if denom.abs() < 1e-12 {
            return None;
        }
        let num = (self.origin - o).dot(&self.normal);
        // Rejections without the division, each implying that the range test below fails:
        // t <= 0 (signs differ or num is zero), or t beyond t_max by far more than rounding.
        if (num > 0.0) != (denom > 0.0)
            || num == 0.0
            || num.abs() > denom.abs() * t_max * (1.0 + 1e-9)
        {
            return None;
        }
        let t = num / denom;
        if !(t > MIN_T && t < t_max) {
            return None;
        }
        let local = o + d * t - self.origin;
        let (a, b) = (local.dot(&self.u), local.dot(&self.v));
        (a >= 0.0 && a <= self.u_len && b >= 0.0 && b <= self.v_len).then_some((t, a, b))
    }

    /// Horizontal bounding box `[min_x, min_y, max_x, max_y]`.
    fn bounds(&self) -> [f64; 4] {
        let pts = [
            self.origin,
            self.origin + self.u * self.u_len,
            self.origin + self.v * self.v_len,
            self.origin + self.u * self.u_len + self.v * self.v_len,
        ];
        bounds_of(pts.iter().map(|p| [p.x, p.y]))
    }
}

/// A sphere (tree crowns), tiling texture mapped by azimuth and height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre.
    pub center: Point3<f64>,
    /// Radius, metres.
    pub radius: f64,
    /// Texture index.
    pub texture: u32,
}

impl Sphere {
    fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let oc = o - self.center;
        let b = oc.dot(d);
        let c = oc.norm_squared() - self.radius * self.radius;
        let disc = b * b - c;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        [-b - s, -b + s].into_iter().find(|t| *t > MIN_T)
    }
}

/// A scene primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Prim {
    /// A textured rectangle.
    Quad(Quad),
    /// A textured sphere.
    Sphere(Sphere),
}

/// A point lamp (no shadows): irradiance `intensity / d²` times the cosine, faded to zero at
/// `radius`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lamp {
    /// Position.
    pub position: Point3<f64>,
    /// Irradiance at 1 m, in units of the ambient light.
    pub intensity: f64,
    /// Range beyond which the lamp is ignored, metres.
    pub radius: f64,
}

/// A box occluder moving along a 2-D path at constant speed, back and forth (or round a loop).
#[derive(Debug, Clone, PartialEq)]
pub struct MovingBox {
    /// Path points (2-D).
    pub path: Vec<[f64; 2]>,
    /// Whether the path is a loop.
    pub looped: bool,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Arc length at t = 0.
    pub start_m: f64,
    /// Size: along the motion, across, height (metres).
    pub size: [f64; 3],
    /// Texture index (stretched on each face).
    pub texture: u32,
}

impl MovingBox {
    /// Footprint centre and heading at time `t`.
    pub fn pose_at(&self, t: f64) -> ([f64; 2], f64) {
        let total: f64 = self.path.windows(2).map(|w| dist2(w[0], w[1])).sum();
        if total <= 0.0 {
            return (self.path.first().copied().unwrap_or([0.0, 0.0]), 0.0);
        }
        let mut s = self.start_m + self.speed_mps * t;
        let mut reverse = false;
        if self.looped {
            s = s.rem_euclid(total);
        } else {
            s = s.rem_euclid(2.0 * total);
            if s > total {
                s = 2.0 * total - s;
                reverse = true;
            }
        }
        let mut acc = 0.0;
        for w in self.path.windows(2) {
            let len = dist2(w[0], w[1]);
            if s <= acc + len || len <= 0.0 {
                let f = if len > 0.0 { (s - acc) / len } else { 0.0 };
                let p = [
                    w[0][0] + (w[1][0] - w[0][0]) * f,
                    w[0][1] + (w[1][1] - w[0][1]) * f,
                ];
                let mut yaw = (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]);
                if reverse ^ (self.speed_mps < 0.0) {
                    yaw += std::f64::consts::PI;
                }
                return (p, yaw);
            }
            acc += len;
        }
        (self.path.last().copied().unwrap_or([0.0, 0.0]), 0.0)
    }
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

fn bounds_of(pts: impl Iterator<Item = [f64; 2]>) -> [f64; 4] {
    pts.fold([f64::MAX, f64::MAX, f64::MIN, f64::MIN], |b, p| {
        [
            b[0].min(p[0]),
            b[1].min(p[1]),
            b[2].max(p[0]),
            b[3].max(p[1]),
        ]
    })
}

/// The quads of a box: footprint centre, size (length along yaw, width, height), bottom z.
/// Without the bottom face. Tiling textures get metre coordinates; faces share `texture`.
pub fn box_quads(
    center: [f64; 2],
    size: [f64; 3],
    yaw: f64,
    bottom: f64,
    texture: u32,
) -> Vec<Quad> {
    let (c, s) = (yaw.cos(), yaw.sin());
    let ex = Vector3::new(c, s, 0.0) * size[0];
    let ey = Vector3::new(-s, c, 0.0) * size[1];
    let ez = Vector3::new(0.0, 0.0, size[2]);
    let base = Point3::new(center[0], center[1], bottom) - ex / 2.0 - ey / 2.0;
    vec![
        Quad::new(base, ex, ez, texture), // front (-y side), normal -y
        Quad::new(base + ex + ey, -ex, ez, texture), // back, normal +y
        Quad::new(base + ey, -ey, ez, texture), // -x side
        Quad::new(base + ex, ey, ez, texture), // +x side
        Quad::new(base + ez, ex, ey, texture), // top
    ]
}

/// Clearance added to an occluder's bounding sphere, metres: far above the rounding errors of
/// the ray-quad test, so a ray missing the sphere cannot hit a face.
const OCCLUDER_BOUND_MARGIN_M: f64 = 1e-3;

/// The faces of a moving box at one time, with a sphere enclosing the box.
#[derive(Debug, Clone, PartialEq)]
pub struct Occluder {
    /// Faces of the box (see [`box_quads`]); callers may drop some (out of range).
    pub quads: Vec<Quad>,
    centre: Point3<f64>,
    radius: f64,
}

impl Occluder {
    /// False if the unit ray `o + t d`, `0 < t < t_max`, misses the bounding sphere.
    fn may_be_hit(&self, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> bool {
        let oc = self.centre - o;
        let b = oc.dot(d);
        let r2 = self.radius * self.radius;
        b > -self.radius && b - self.radius < t_max && oc.norm_squared() - b * b <= r2
    }
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the ray, metres.
    pub t: f64,
    /// Unit normal facing the ray origin.
    pub normal: Vector3<f64>,
    /// Texture index.
    pub texture: u32,
    /// Texture coordinates (metres for tiling, 0..1 for stretched textures).
    pub uv: [f64; 2],
    /// Whether the hit is on static geometry (not an occluder).
    pub is_static: bool,
}

/// The scene: static primitives in a grid, planes, lamps, occluders and textures.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Static primitives.
    pub prims: Vec<Prim>,
    /// Textures referenced by index.
    pub textures: Vec<Texture>,
    /// Point lamps.
    pub lamps: Vec<Lamp>,
    /// Moving occluders.
    pub occluders: Vec<MovingBox>,
    /// Texture of the ground plane z = 0.
    pub ground_texture: u32,
    /// Ceiling plane height and texture.
    pub ceiling: Option<(f64, u32)>,
    grid: Grid,
}

#[derive(Debug, Clone)]
struct Grid {
    min: [f64; 2],
    dims: [usize; 2],
    /// Indices of the primitives overlapping each cell, ascending.
    cells: Vec<Vec<u32>>,
    lamp_cells: Vec<Vec<u32>>,
}

impl Grid {
    /// Cell index along `axis` (0: x, 1: y) of coordinate `v`, clamped to the grid.
    fn cell(&self, v: f64, axis: usize) -> usize {
        (floor((v - self.min[axis]) / CELL_M).max(0.0) as usize).min(self.dims[axis] - 1)
    }

    fn cell_range(&self, b: [f64; 4]) -> (usize, usize, usize, usize) {
        (
            self.cell(b[0], 0),
            self.cell(b[1], 1),
            self.cell(b[2], 0),
            self.cell(b[3], 1),
        )
    }
}

impl Scene {
    /// Builds the grid over the given primitives and lamps.
    pub fn new(
        prims: Vec<Prim>,
        textures: Vec<Texture>,
        lamps: Vec<Lamp>,
        occluders: Vec<MovingBox>,
        ground_texture: u32,
        ceiling: Option<(f64, u32)>,
    ) -> Self {
        let prim_bounds: Vec<[f64; 4]> = prims.iter().map(prim_bounds).collect();
        let all = prim_bounds
            .iter()
            .flat_map(|b| [[b[0], b[1]], [b[2], b[3]]])
            .chain(lamps.iter().map(|l| [l.position.x, l.position.y]));
        let mut b = bounds_of(all);
        if b[0] > b[2] {
            b = [0.0, 0.0, 1.0, 1.0];
        }
        let min = [b[0] - GRID_PAD_M, b[1] - GRID_PAD_M];
        let dims = [
            ((b[2] - min[0] + GRID_PAD_M) / CELL_M).ceil().max(1.0) as usize,
            ((b[3] - min[1] + GRID_PAD_M) / CELL_M).ceil().max(1.0) as usize,
        ];
        let mut grid = Grid {
            min,
            dims,
            cells: vec![Vec::new(); dims[0] * dims[1]],
            lamp_cells: vec![Vec::new(); dims[0] * dims[1]],
        };
        for (i, pb) in prim_bounds.iter().enumerate() {
            let (x0, y0, x1, y1) = grid.cell_range(*pb);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    grid.cells[y * dims[0] + x].push(i as u32);
                }
            }
        }
        for (i, l) in lamps.iter().enumerate() {
            let p = l.position;
            let lb = [
                p.x - l.radius,
                p.y - l.radius,
                p.x + l.radius,
                p.y + l.radius,
            ];
            let (x0, y0, x1, y1) = grid.cell_range(lb);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    grid.lamp_cells[y * dims[0] + x].push(i as u32);
                }
            }
        }
        Self {
            prims,
            textures,
            lamps,
            occluders,
            ground_texture,
            ceiling,
            grid,
        }
    }

    /// Lamps whose range may cover the horizontal position of `p`.
    pub fn lamps_near(&self, p: &Point3<f64>) -> impl Iterator<Item = &Lamp> {
        let (x, y) = (self.grid.cell(p.x, 0), self.grid.cell(p.y, 1));
        self.grid.lamp_cells[y * self.grid.dims[0] + x]
            .iter()
            .map(move |&i| &self.lamps[i as usize])
    }

    /// The occluder boxes at time `t` (None: no occluders).
    pub fn occluders_at(&self, t: Option<f64>) -> Vec<Occluder> {
        let Some(t) = t else { return Vec::new() };
        self.occluders
            .iter()
            .map(|o| {
                let (c, yaw) = o.pose_at(t);
                let s = o.size;
                Occluder {
                    quads: box_quads(c, s, yaw, 0.0, o.texture),
                    centre: Point3::new(c[0], c[1], s[2] / 2.0),
                    radius: (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt() / 2.0
                        + OCCLUDER_BOUND_MARGIN_M,
                }
            })
            .collect()
    }

    /// Nearest hit along the unit ray `o + t d`, `t < t_max`, against static geometry and the
    /// given occluders' quads.
    pub fn cast(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
        occluders: &[Occluder],
    ) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut best_t = t_max;
        // Planes.
        if d.z < -1e-12 {
            let t = -o.z / d.z;
            if t > MIN_T && t < best_t {
                best_t = t;
                let p = o + d * t;
                best = Some(self.plane_hit(t, p, Vector3::z(), self.ground_texture));
            }
        }
        if let Some((h, tex)) = self.ceiling {
            if d.z > 1e-12 {
                let t = (h - o.z) / d.z;
                if t > MIN_T && t < best_t {
                    best_t = t;
                    let p = o + d * t;
                    best = Some(self.plane_hit(t, p, -Vector3::z(), tex));
                }
            }
        }
        for occluder in occluders {
            if !occluder.may_be_hit(o, d, best_t) {
                continue;
            }
            for q in &occluder.quads {
                if let Some((t, a, b)) = q.intersect(o, d, best_t) {
                    best_t = t;
                    best = Some(Hit {
                        t,
                        normal: facing(q.normal, d),
                        texture: q.texture,
                        uv: [a / q.u_len, b / q.v_len],
                        is_static: false,
                    });
                }
            }
        }
        self.traverse(o, d, &mut best_t, &mut best);
        best
    }

    fn plane_hit(&self, t: f64, p: Point3<f64>, normal: Vector3<f64>, texture: u32) -> Hit {
        Hit {
            t,
            normal,
            texture,
            uv: [p.x, p.y],
            is_static: true,
        }
    }

    /// Tests the primitives of `cell` except those also listed in `tested` (the previous cell
    /// of the ray: a repeated test gives the same `t` and cannot beat the best hit, so skipping
    /// it leaves the result unchanged). Both lists ascend.
    fn test_cell(
        &self,
        cell: &[u32],
        tested: &[u32],
        o: &Point3<f64>,
        d: &Vector3<f64>,
        best_t: &mut f64,
        best: &mut Option<Hit>,
    ) {
        let mut tested = tested.iter().copied().peekable();
        for &i in cell {
            while tested.next_if(|&j| j < i).is_some() {}
            if tested.next_if_eq(&i).is_some() {
                continue;
            }
            match &self.prims[i as usize] {
                Prim::Quad(q) => {
                    if let Some((t, a, b)) = q.intersect(o, d, *best_t) {
                        *best_t = t;
                        let tiled = matches!(
                            self.textures[q.texture as usize].mapping,
                            super::texture::Mapping::Tiling { .. }
                        );
                        let uv = if tiled {
                            [a + q.uv_offset[0], b + q.uv_offset[1]]
                        } else {
                            [a / q.u_len, b / q.v_len]
                        };
                        *best = Some(Hit {
                            t,
                            normal: facing(q.normal, d),
                            texture: q.texture,
                            uv,
                            is_static: true,
                        });
                    }
                }
                Prim::Sphere(s) => {
                    if let Some(t) = s.intersect(o, d) {
                        if t < *best_t {
                            *best_t = t;
                            let p = o + d * t;
                            let n = (p - s.center) / s.radius;
                            let az = n.y.atan2(n.x) * s.radius;
                            *best = Some(Hit {
                                t,
                                normal: facing(n, d),
                                texture: s.texture,
                                uv: [az, p.z],
                                is_static: true,
                            });
                        }
                    }
                }
            }
        }
    }

    /// 2-D DDA over the grid cells under the ray, stopping once the best hit is closer than
    /// the next cell boundary.
    fn traverse(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        best_t: &mut f64,
        best: &mut Option<Hit>,
    ) {
        let g = &self.grid;
        let max = [
            g.min[0] + g.dims[0] as f64 * CELL_M,
            g.min[1] + g.dims[1] as f64 * CELL_M,
        ];
        let (mut t0, mut t1) = (0.0f64, *best_t);
        for k in 0..2 {
            let (ok, dk) = (o[k], d[k]);
            if dk.abs() < 1e-12 {
                if ok < g.min[k] || ok > max[k] {
                    return;
                }
            } else {
                let (a, b) = ((g.min[k] - ok) / dk, (max[k] - ok) / dk);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 > t1 {
            return;
        }
        let p = o + d * t0;
        let mut cell = [0usize; 2];
        let mut step = [0i64; 2];
        let mut t_next = [f64::INFINITY; 2];
        let mut t_delta = [f64::INFINITY; 2];
        for k in 0..2 {
            let c = floor((p[k] - g.min[k]) / CELL_M).clamp(0.0, (g.dims[k] - 1) as f64);
            cell[k] = c as usize;
            if d[k] > 1e-12 {
                step[k] = 1;
                t_delta[k] = CELL_M / d[k];
                t_next[k] = (g.min[k] + (c + 1.0) * CELL_M - o[k]) / d[k];
            } else if d[k] < -1e-12 {
                step[k] = -1;
                t_delta[k] = -CELL_M / d[k];
                t_next[k] = (g.min[k] + c * CELL_M - o[k]) / d[k];
            }
        }
        let mut tested: &[u32] = &[];
        loop {
            let prims = &g.cells[cell[1] * g.dims[0] + cell[0]];
            self.test_cell(prims, tested, o, d, best_t, best);
            tested = prims;
            let k = if t_next[0] < t_next[1] { 0 } else { 1 };
            if *best_t <= t_next[k] || t_next[k] > t1 || step[k] == 0 {
                return;
            }
            let next = cell[k] as i64 + step[k];
            if next < 0 || next >= g.dims[k] as i64 {
                return;
            }
            cell[k] = next as usize;
            t_next[k] += t_delta[k];
        }
    }
}

fn facing(n: Vector3<f64>, d: &Vector3<f64>) -> Vector3<f64> {
    if n.dot(d) > 0.0 {
        -n
    } else {
        n
    }
}

fn prim_bounds(p: &Prim) -> [f64; 4] {
    match p {
        Prim::Quad(q) => q.bounds(),
        Prim::Sphere(s) => [
            s.center.x - s.radius,
            s.center.y - s.radius,
            s.center.x + s.radius,
            s.center.y + s.radius,
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::texture::emissive;

    fn wall_scene() -> Scene {
        // A wall at x = 5 facing -x, 10 m wide (y from -5 to 5), 3 m high; sphere at (0, 8, 1).
        let wall = Quad::new(
            Point3::new(5.0, 5.0, 0.0),
            Vector3::new(0.0, -10.0, 0.0),
            Vector3::new(0.0, 0.0, 3.0),
            0,
        );
        let ball = Sphere {
            center: Point3::new(0.0, 8.0, 1.0),
            radius: 0.5,
            texture: 0,
        };
        Scene::new(
            vec![Prim::Quad(wall), Prim::Sphere(ball)],
            vec![emissive([1.0; 3])],
            Vec::new(),
            Vec::new(),
            0,
            None,
        )
    }

    #[test]
    fn cast_hits_wall_sphere_and_ground() {
        let s = wall_scene();
        let o = Point3::new(0.0, 0.0, 1.0);
        let h = s.cast(&o, &Vector3::x(), 100.0, &[]).expect("wall");
        assert!((h.t - 5.0).abs() < 1e-9);
        assert!((h.normal + Vector3::x()).norm() < 1e-12);
        let h = s.cast(&o, &Vector3::y(), 100.0, &[]).expect("sphere");
        assert!((h.t - 7.5).abs() < 1e-9);
        let down = Vector3::new(1.0, 0.0, -1.0).normalize();
        let h = s.cast(&o, &down, 100.0, &[]).expect("ground");
        assert!((h.t - 2f64.sqrt()).abs() < 1e-9);
        assert!(s.cast(&o, &-Vector3::x(), 100.0, &[]).is_none());
        // From outside the grid, towards the scene.
        let far = Point3::new(-50.0, 0.0, 1.0);
        let h = s
            .cast(&far, &Vector3::x(), 100.0, &[])
            .expect("wall from afar");
        assert!((h.t - 55.0).abs() < 1e-9);
    }

    #[test]
    fn occluder_moves_back_and_forth() {
        let b = MovingBox {
            path: vec![[0.0, 0.0], [10.0, 0.0]],
            looped: false,
            speed_mps: 1.0,
            start_m: 0.0,
            size: [0.3, 0.5, 1.75],
            texture: 0,
        };
        assert!((b.pose_at(4.0).0[0] - 4.0).abs() < 1e-12);
        let (p, yaw) = b.pose_at(14.0);
        assert!((p[0] - 6.0).abs() < 1e-12);
        assert!((yaw - std::f64::consts::PI).abs() < 1e-12);
    }
}
