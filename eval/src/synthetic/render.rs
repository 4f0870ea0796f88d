//! Ray-cast image formation of the synthetic phone camera.
//!
//! Per pixel (`supersample`² rays, averaged): radiance = albedo · irradiance + emission, with
//! irradiance = ambient · (0.7 + 0.3 n_z) (an overcast sky dome: floors brighter than walls,
//! ceilings darker) plus the point lamps in range (`I cosθ / (d² + d₀²)`, faded to zero at
//! their range; no shadows), then exponential haze towards the sky colour; rays that escape
//! see the sky.
//!
//! Motion blur: the sharp image at the exposure midpoint is gathered along each pixel's image
//! motion during the exposure: the pixel's world point (static geometry; the direction for the
//! sky) is projected through the camera poses at `t ± exposure/2`, and samples along that
//! segment are averaged (exact per-pixel rotation and translation blur for static geometry).
//!
//! Sensor: exposure gain, vignetting `1 − v·r²` (r = 1 at the image corner), sRGB-like gamma
//! 1/2.2, then Gaussian read noise and signal-dependent shot noise (variance
//! `shot_noise · level`) in 8-bit grey levels, rounding and clipping.

use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::camera::Intrinsics;
use super::rounding::{ceil, round_to_u8};
use super::scene::{Hit, Scene};
use super::world::Lighting;

/// Radiance of an emissive texel (lamp heads, lit windows), exposure units.
const EMISSIVE_RADIANCE: f64 = 2.0;
/// Softening distance of the lamps' inverse-square law, metres.
const LAMP_SOFTENING_M: f64 = 0.3;
/// Longest ray, metres.
const MAX_RAY_M: f64 = 250.0;
/// Most samples along a motion-blur path.
const MAX_BLUR_SAMPLES: usize = 12;
/// Display gamma.
const GAMMA: f64 = 2.2;
/// Occluders farther than this from the camera are not tested, metres.
const OCCLUDER_RANGE_M: f64 = 60.0;
/// Occluder faces farther than this behind the camera are not tested, metres.
const OCCLUDER_BEHIND_M: f64 = 5.0;

/// What the renderer needs besides the scene.
#[derive(Debug, Clone)]
pub struct RenderSettings {
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Rays per pixel side.
    pub supersample: u32,
    /// Light, exposure and noise.
    pub lighting: Lighting,
    /// Unit rays (camera frame) through the pixel centres, row-major.
    centre_rays: Vec<Vector3<f64>>,
    /// Display transfer: 8-bit level of linear value `i / (GAMMA_LUT_SIZE - 1)`.
    gamma_lut: Vec<f64>,
}

/// Entries of the gamma lookup table.
const GAMMA_LUT_SIZE: usize = 4096;

impl RenderSettings {
    /// Settings with the per-pixel rays and the tone curve precomputed.
    pub fn new(intrinsics: Intrinsics, supersample: u32, lighting: Lighting) -> Self {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let centre_rays = (0..w * h)
            .map(|i| intrinsics.unproject((i % w) as f64 + 0.5, (i / w) as f64 + 0.5))
            .collect();
        let gamma_lut = (0..GAMMA_LUT_SIZE)
            .map(|i| 255.0 * (i as f64 / (GAMMA_LUT_SIZE - 1) as f64).powf(1.0 / GAMMA))
            .collect();
        Self {
            intrinsics,
            supersample,
            lighting,
            centre_rays,
            gamma_lut,
        }
    }

    /// 8-bit level (before noise) of a linear value in [0, 1], interpolated in the table.
    fn level(&self, linear: f64) -> f64 {
        let x = linear.clamp(0.0, 1.0) * (GAMMA_LUT_SIZE - 1) as f64;
        let i = (x as usize).min(GAMMA_LUT_SIZE - 2);
        let f = x - i as f64;
        self.gamma_lut[i] * (1.0 - f) + self.gamma_lut[i + 1] * f
    }
}

/// Linear radiance image with each pixel's world point (None for the sky); reused from frame to
/// frame.
#[derive(Debug, Clone, Default)]
pub struct LinearImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major linear RGB.
    pub rgb: Vec<[f64; 3]>,
    /// World point seen through the pixel centre.
    pub points: Vec<Option<Point3<f64>>>,
}

/// Image buffers of one rendering thread, reused from frame to frame.
#[derive(Debug, Clone, Default)]
pub struct RenderBuffers {
    sharp: LinearImage,
    blurred: Vec<[f64; 3]>,
    bytes: Vec<u8>,
}

impl RenderBuffers {
    /// Takes back the storage of an image from [`render_image`] for the next frame.
    pub fn recycle(&mut self, img: RgbImage) {
        self.bytes = img.into_raw();
    }
}

fn shade(scene: &Scene, hit: &Hit, p: &Point3<f64>, lighting: &Lighting) -> [f64; 3] {
    let tex = &scene.textures[hit.texture as usize];
    let (albedo, emission) = tex.sample(hit.uv[0], hit.uv[1]);
    let mut irradiance = lighting.ambient * (0.7 + 0.3 * hit.normal.z);
    for lamp in scene.lamps_near(p) {
        let l = lamp.position - p;
        let d2 = l.norm_squared();
        let d = d2.sqrt();
        if d >= lamp.radius || d < 1e-9 {
            continue;
        }
        let cos = hit.normal.dot(&l) / d;
        if cos > 0.0 {
            let fade = (1.0 - d / lamp.radius).powi(2);
            irradiance += lamp.intensity * cos / (d2 + LAMP_SOFTENING_M * LAMP_SOFTENING_M) * fade;
        }
    }
    let e = emission * EMISSIVE_RADIANCE;
    let mut c = [
        albedo[0] * irradiance + e,
        albedo[1] * irradiance + e,
        albedo[2] * irradiance + e,
    ];
    if lighting.haze_per_m > 0.0 {
        let f = (-lighting.haze_per_m * hit.t).exp();
        for (ck, sky) in c.iter_mut().zip(lighting.sky) {
            *ck = *ck * f + sky * (1.0 - f);
        }
    }
    c
}

/// Renders the sharp linear image seen by `world_from_cam` at scene time `time` into `img`.
pub fn render_linear(
    scene: &Scene,
    settings: &RenderSettings,
    world_from_cam: &Isometry3<f64>,
    time: f64,
    img: &mut LinearImage,
) {
    let k = &settings.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let o = Point3::from(world_from_cam.translation.vector);
    let rot = world_from_cam.rotation.to_rotation_matrix();
    let forward = rot * Vector3::z();
    // Occluders in range and not behind the camera (their faces are within a few metres of
    // the box origin corner).
    let mut occluders = scene.occluders_at(Some(time));
    for occluder in &mut occluders {
        occluder.quads.retain(|q| {
            let rel = q.origin - o;
            rel.norm() < OCCLUDER_RANGE_M && rel.dot(&forward) > -OCCLUDER_BEHIND_M
        });
    }
    let ss = settings.supersample.max(1) as usize;
    img.width = w;
    img.height = h;
    // Every pixel is written below.
    img.rgb.resize(w * h, [0.0; 3]);
    img.points.resize(w * h, None);
    let (rgb, points) = (&mut img.rgb, &mut img.points);
    let trace = |d: &Vector3<f64>| match scene.cast(&o, d, MAX_RAY_M, &occluders) {
        Some(hit) => {
            let p = o + d * hit.t;
            (shade(scene, &hit, &p, &settings.lighting), Some(p))
        }
        None => (settings.lighting.sky, None),
    };
    for y in 0..h {
        for x in 0..w {
            let centre = rot * settings.centre_rays[y * w + x];
            let (c, point) = trace(&centre);
            points[y * w + x] = point;
            if ss == 1 {
                rgb[y * w + x] = c;
                continue;
            }
            let mut acc = [0.0; 3];
            for sy in 0..ss {
                for sx in 0..ss {
                    let u = x as f64 + (sx as f64 + 0.5) / ss as f64;
                    let v = y as f64 + (sy as f64 + 0.5) / ss as f64;
                    let (c, _) = trace(&(rot * k.unproject(u, v)));
                    for i in 0..3 {
                        acc[i] += c[i];
                    }
                }
            }
            let n = (ss * ss) as f64;
            rgb[y * w + x] = [acc[0] / n, acc[1] / n, acc[2] / n];
        }
    }
}

/// The sharp image at pixel position (x, y), bilinear between pixel centres, clamped to the
/// image.
fn bilinear(img: &LinearImage, x: f64, y: f64) -> [f64; 3] {
    let (fx, fy) = (
        (x - 0.5).clamp(0.0, (img.width - 1) as f64),
        (y - 0.5).clamp(0.0, (img.height - 1) as f64),
    );
    // Truncation is the floor here: fx, fy are not negative (NaN gives 0 either way).
    let (x0, y0) = (fx as usize, fy as usize);
    let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
    let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
    let (row0, row1) = (y0 * img.width, y1 * img.width);
    let (p00, p10) = (img.rgb[row0 + x0], img.rgb[row0 + x1]);
    let (p01, p11) = (img.rgb[row1 + x0], img.rgb[row1 + x1]);
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let top = p00[k] * (1.0 - ax) + p10[k] * ax;
        let bottom = p01[k] * (1.0 - ax) + p11[k] * ax;
        *o = top * (1.0 - ay) + bottom * ay;
    }
    out
}

/// Applies motion blur to `img` into `out`: `start` and `end` are the camera poses at the
/// exposure's ends.
pub fn motion_blur(
    img: &LinearImage,
    settings: &RenderSettings,
    world_from_cam: &Isometry3<f64>,
    start: &Isometry3<f64>,
    end: &Isometry3<f64>,
    out: &mut Vec<[f64; 3]>,
) {
    let k = &settings.intrinsics;
    let (start_inv, end_inv) = (start.inverse(), end.inverse());
    // Rotations from this camera's frame into the exposure's end cameras (sky pixels).
    let (start_from_cam, end_from_cam) = (
        (start_inv.rotation * world_from_cam.rotation).to_rotation_matrix(),
        (end_inv.rotation * world_from_cam.rotation).to_rotation_matrix(),
    );
    // Sample positions s / (n - 1) along the path, per sample count n.
    let mut fractions = [[0.0; MAX_BLUR_SAMPLES]; MAX_BLUR_SAMPLES + 1];
    for (n, row) in fractions.iter_mut().enumerate().skip(2) {
        for (s, f) in row.iter_mut().take(n).enumerate() {
            *f = s as f64 / (n - 1) as f64;
        }
    }
    out.clear();
    out.extend_from_slice(&img.rgb);
    for y in 0..img.height {
        for x in 0..img.width {
            let i = y * img.width + x;
            let (pa, pb) = match img.points[i] {
                Some(p) => (
                    k.project(&(start_inv * p).coords),
                    k.project(&(end_inv * p).coords),
                ),
                None => {
                    let d = settings.centre_rays[i];
                    (
                        k.project(&(start_from_cam * d)),
                        k.project(&(end_from_cam * d)),
                    )
                }
            };
            let (Some(pa), Some(pb)) = (pa, pb) else {
                continue;
            };
            let len = ((pb[0] - pa[0]).powi(2) + (pb[1] - pa[1]).powi(2)).sqrt();
            let n = (ceil(len) as usize + 1).min(MAX_BLUR_SAMPLES);
            if n < 2 {
                continue;
            }
            // Gather the sharp image along the pixel's motion, centred on the pixel.
            let (cx, cy) = ((pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0);
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            let mut acc = [0.0; 3];
            for &f in &fractions[n][..n] {
                let (sx, sy) = (
                    pa[0] + (pb[0] - pa[0]) * f - cx + px,
                    pa[1] + (pb[1] - pa[1]) * f - cy + py,
                );
                let c = bilinear(img, sx, sy);
                for k in 0..3 {
                    acc[k] += c[k];
                }
            }
            out[i] = [acc[0] / n as f64, acc[1] / n as f64, acc[2] / n as f64];
        }
    }
}

/// Exposure, vignetting, gamma and sensor noise of the `width` x `height` linear image `rgb`:
/// the 8-bit image the phone would store, in the storage `bytes` (any content).
pub fn develop(
    rgb: &[[f64; 3]],
    width: usize,
    height: usize,
    settings: &RenderSettings,
    noise_seed: u64,
    mut bytes: Vec<u8>,
) -> RgbImage {
    let lighting = &settings.lighting;
    let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
    let (w, h) = (width, height);
    let (hx, hy) = (w as f64 / 2.0, h as f64 / 2.0);
    let r_max2 = hx * hx + hy * hy;
    bytes.resize(w * h * 3, 0);
    let rows = rgb.chunks_exact(w).zip(bytes.chunks_exact_mut(w * 3));
    for (y, (row, out)) in rows.take(h).enumerate() {
        for (x, (c, px)) in row.iter().zip(out.chunks_exact_mut(3)).enumerate() {
            let (dx, dy) = (x as f64 + 0.5 - hx, y as f64 + 0.5 - hy);
            let vig = 1.0 - lighting.vignetting * (dx * dx + dy * dy) / r_max2;
            for (&ck, byte) in c.iter().zip(px) {
                let linear = (ck * lighting.exposure_gain * vig).clamp(0.0, 1.0);
                let level = settings.level(linear);
                let sigma = (lighting.read_noise.powi(2) + lighting.shot_noise * level).sqrt();
                let z: f64 = StandardNormal.sample(&mut rng);
                *byte = round_to_u8(level + sigma * z);
            }
        }
    }
    RgbImage::from_raw(w as u32, h as u32, bytes).expect("one RGB triple per pixel")
}

/// Renders the final image of a camera at `time` (the exposure midpoint) whose pose over the
/// exposure is given by `pose_at(t)` (world_from_cam), exposed for `exposure_s` seconds (the
/// window of the motion blur; the lighting's `exposure_time_s` is the nominal value).
pub fn render_image(
    scene: &Scene,
    settings: &RenderSettings,
    pose_at: &dyn Fn(f64) -> Isometry3<f64>,
    time: f64,
    exposure_s: f64,
    noise_seed: u64,
    buffers: &mut RenderBuffers,
) -> RgbImage {
    let world_from_cam = pose_at(time);
    let RenderBuffers {
        sharp,
        blurred,
        bytes,
    } = buffers;
    render_linear(scene, settings, &world_from_cam, time, sharp);
    let half = exposure_s / 2.0;
    let rgb = if half > 0.0 {
        motion_blur(
            sharp,
            settings,
            &world_from_cam,
            &pose_at(time - half),
            &pose_at(time + half),
            blurred,
        );
        blurred
    } else {
        &sharp.rgb
    };
    let bytes = std::mem::take(bytes);
    develop(rgb, sharp.width, sharp.height, settings, noise_seed, bytes)
}
