//! The one decoder for networks with SuperPoint's head layout (SuperPoint, XFeat).
//!
//! Input: keypoint logits `[65, Hc, Wc]` at 1/8 of the network's input resolution (channel
//! `c < 64` is the pixel at row `c / 8`, column `c % 8` of its 8x8 cell; channel 64 is the
//! "no keypoint" dustbin) and a dense descriptor map `[D, Hc, Wc]`.
//!
//! 1. softmax over the 65 channels of each cell, drop the dustbin, depth-to-space to a full
//!    resolution heatmap `[8 Hc, 8 Wc]`;
//! 2. non-maximum suppression: keep a pixel when it equals the maximum of its
//!    `(2r+1) x (2r+1)` window (ties all survive, like a max-pool NMS) and exceeds the threshold;
//! 3. drop keypoints closer than `border` pixels to the edge;
//! 4. optionally multiply each score by a reliability map sampled at the keypoint (XFeat);
//! 5. keep the `max_keypoints` best (ties broken by row, then column, so the order is stable);
//! 6. sample the descriptors bilinearly at the keypoint's position in the descriptor grid and
//!    L2-normalise them.
//!
//! ## Coordinates
//! Keypoints use COLMAP's convention: the centre of the top-left pixel is `(0.5, 0.5)`, so the
//! heatmap pixel of column `i` has `x = i + 0.5`. A descriptor cell `j` covers pixels
//! `8j .. 8j+8`, its centre is at `x = 8j + 4`, so a keypoint at `x` samples the grid at
//! `u = x / 8 - 0.5` (clamped to the grid). When the network ran on a resized image, `x` is
//! scaled by `original_width / network_width` (pixel-area scaling, exact for the convention).

use crate::{Error, Result};

/// Number of pixels per side of a SuperPoint-style cell.
pub const CELL: usize = 8;

/// Number of logit channels per cell: 64 pixels + the dustbin.
pub const LOGIT_CHANNELS: usize = CELL * CELL + 1;

/// Parameters of the decoder. The default is XFeat's recipe (see `../shared/README.md`):
/// 5x5 NMS, threshold 0.05, no border, top 4096.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecoderConfig {
    /// NMS radius in pixels: the window is `(2r+1)` wide. 0 disables NMS.
    pub nms_radius: usize,
    /// Minimum heatmap value (after softmax) of a keypoint, exclusive.
    pub threshold: f32,
    /// Keypoints closer than this many pixels to the image edge are dropped.
    pub border: usize,
    /// Keep at most this many keypoints (the best scores); `None` keeps all.
    pub max_keypoints: Option<usize>,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self {
            nms_radius: 2,
            threshold: 0.05,
            border: 0,
            max_keypoints: Some(4096),
        }
    }
}

impl DecoderConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::Config`] when the threshold is not finite or `max_keypoints` is 0.
    pub fn validate(&self) -> Result<()> {
        if !self.threshold.is_finite() {
            return Err(Error::Config("keypoint threshold must be finite".into()));
        }
        if self.max_keypoints == Some(0) {
            return Err(Error::Config("max_keypoints must be at least 1".into()));
        }
        Ok(())
    }
}

/// A keypoint in image pixels (COLMAP convention: top-left pixel centre at `(0.5, 0.5)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column coordinate, pixels.
    pub x: f32,
    /// Row coordinate, pixels.
    pub y: f32,
    /// Detection score (heatmap value, times the reliability for XFeat).
    pub score: f32,
}

/// Keypoints with their L2-normalised descriptors, for one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    /// The keypoints, best score first.
    pub keypoints: Vec<Keypoint>,
    /// Row-major `keypoints.len() x dim` descriptors, each of unit L2 norm.
    pub descriptors: Vec<f32>,
    /// Descriptor length.
    pub dim: usize,
    /// Width of the image the keypoints refer to, pixels.
    pub width: usize,
    /// Height of the image the keypoints refer to, pixels.
    pub height: usize,
}

impl Features {
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True when no keypoint was found.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// The descriptor of keypoint `i`.
    pub fn descriptor(&self, i: usize) -> &[f32] {
        &self.descriptors[i * self.dim..(i + 1) * self.dim]
    }
}

/// A dense `[channels, height, width]` map borrowed from a network output.
#[derive(Debug, Clone, Copy)]
pub struct DenseMap<'a> {
    /// Number of channels.
    pub channels: usize,
    /// Grid height.
    pub height: usize,
    /// Grid width.
    pub width: usize,
    /// `channels * height * width` values, channel-major.
    pub data: &'a [f32],
}

impl<'a> DenseMap<'a> {
    /// A map over `data`, checking its length.
    ///
    /// # Errors
    /// [`Error::Config`] when `data` does not hold `channels * height * width` values.
    pub fn new(channels: usize, height: usize, width: usize, data: &'a [f32]) -> Result<Self> {
        if data.len() != channels * height * width || height == 0 || width == 0 {
            return Err(Error::Config(format!(
                "dense map [{channels}, {height}, {width}] cannot hold {} values",
                data.len()
            )));
        }
        Ok(Self {
            channels,
            height,
            width,
            data,
        })
    }

    /// Bilinear sample of every channel at grid position `(u, v)` (column, row; cell centres
    /// at integers), clamped to the grid, into `out` (`channels` long).
    pub fn sample_bilinear(&self, u: f32, v: f32, out: &mut [f32]) {
        let u = u.clamp(0.0, (self.width - 1) as f32);
        let v = v.clamp(0.0, (self.height - 1) as f32);
        let (u0, v0) = (u.floor() as usize, v.floor() as usize);
        let (u1, v1) = ((u0 + 1).min(self.width - 1), (v0 + 1).min(self.height - 1));
        let (fu, fv) = (u - u0 as f32, v - v0 as f32);
        let w00 = (1.0 - fu) * (1.0 - fv);
        let w01 = fu * (1.0 - fv);
        let w10 = (1.0 - fu) * fv;
        let w11 = fu * fv;
        let plane = self.height * self.width;
        for (c, o) in out.iter_mut().enumerate().take(self.channels) {
            let p = &self.data[c * plane..(c + 1) * plane];
            *o = w00 * p[v0 * self.width + u0]
                + w01 * p[v0 * self.width + u1]
                + w10 * p[v1 * self.width + u0]
                + w11 * p[v1 * self.width + u1];
        }
    }
}

/// A full-resolution keypoint probability map, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    /// Width, pixels (`8 Wc`).
    pub width: usize,
    /// Height, pixels (`8 Hc`).
    pub height: usize,
    /// `width * height` probabilities.
    pub data: Vec<f32>,
}

/// Steps 1 of the decoder: softmax over the 65 logits of each cell, dustbin dropped,
/// depth-to-space.
///
/// # Errors
/// [`Error::Config`] when `logits` does not have 65 channels.
pub fn heatmap_from_logits(logits: &DenseMap<'_>) -> Result<Heatmap> {
    if logits.channels != LOGIT_CHANNELS {
        return Err(Error::Config(format!(
            "keypoint logits have {} channels, expected {LOGIT_CHANNELS}",
            logits.channels
        )));
    }
    let (hc, wc) = (logits.height, logits.width);
    let (w, h) = (wc * CELL, hc * CELL);
    let plane = hc * wc;
    let mut data = vec![0.0f32; w * h];
    let mut cell = [0.0f32; LOGIT_CHANNELS];
    for i in 0..hc {
        for j in 0..wc {
            let at = i * wc + j;
            for (c, v) in cell.iter_mut().enumerate() {
                *v = logits.data[c * plane + at];
            }
            let max = cell.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            // Summed in f64: 65 terms near 1e-6 next to one near 1 lose ~4e-6 in f32.
            let mut sum = 0.0f64;
            for v in cell.iter_mut() {
                *v = (*v - max).exp();
                sum += f64::from(*v);
            }
            for (c, &v) in cell.iter().take(CELL * CELL).enumerate() {
                let (r, s) = (c / CELL, c % CELL);
                data[(i * CELL + r) * w + j * CELL + s] = (f64::from(v) / sum) as f32;
            }
        }
    }
    Ok(Heatmap {
        width: w,
        height: h,
        data,
    })
}

/// Separable max filter of radius `r` (window clipped at the edges).
fn max_filter(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut rows = vec![0.0f32; w * h];
    for y in 0..h {
        let line = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            rows[y * w + x] = line[a..=b]
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max);
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
        for x in 0..w {
            out[y * w + x] = (a..=b)
                .map(|yy| rows[yy * w + x])
                .fold(f32::NEG_INFINITY, f32::max);
        }
    }
    out
}

/// A detection on the network's pixel grid: column, row and score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridDetection {
    /// Column index in the heatmap.
    pub col: usize,
    /// Row index in the heatmap.
    pub row: usize,
    /// Score (heatmap value, times the reliability when given).
    pub score: f32,
}

/// Steps 2-5: NMS, threshold, border, reliability, top-k, on the heatmap's pixel grid.
/// Sorted by score (best first), ties by row then column.
pub fn detect(
    heatmap: &Heatmap,
    config: &DecoderConfig,
    reliability: Option<&DenseMap<'_>>,
) -> Vec<GridDetection> {
    let (w, h) = (heatmap.width, heatmap.height);
    let local_max = if config.nms_radius > 0 {
        Some(max_filter(&heatmap.data, w, h, config.nms_radius))
    } else {
        None
    };
    let b = config.border;
    let mut out = Vec::new();
    let mut rel = [0.0f32; 1];
    for row in b..h.saturating_sub(b) {
        for col in b..w.saturating_sub(b) {
            let v = heatmap.data[row * w + col];
            if v <= config.threshold {
                continue;
            }
            if let Some(m) = &local_max {
                if v < m[row * w + col] {
                    continue;
                }
            }
            let mut score = v;
            if let Some(r) = reliability {
                let (u, vv) = grid_position(col as f32 + 0.5, row as f32 + 0.5);
                r.sample_bilinear(u, vv, &mut rel);
                score *= rel[0];
            }
            out.push(GridDetection { col, row, score });
        }
    }
    let order = |a: &GridDetection, b: &GridDetection| {
        b.score
            .total_cmp(&a.score)
            .then(a.row.cmp(&b.row))
            .then(a.col.cmp(&b.col))
    };
    if let Some(k) = config.max_keypoints {
        if out.len() > k {
            out.select_nth_unstable_by(k - 1, order);
            out.truncate(k);
        }
    }
    out.sort_by(order);
    out
}

/// The descriptor-grid position `(u, v)` of a network-image point `(x, y)` (COLMAP pixels).
pub fn grid_position(x: f32, y: f32) -> (f32, f32) {
    (x / CELL as f32 - 0.5, y / CELL as f32 - 0.5)
}

/// The whole decoder. `logits` `[65, Hc, Wc]`, `descriptors` `[D, Hc, Wc]`, optional
/// `reliability` `[1, Hc, Wc]`; keypoints are returned in an image of
/// `original_width x original_height` pixels (the network input was `8 Wc x 8 Hc`).
///
/// # Errors
/// [`Error::Config`] when the maps disagree in size or the configuration is invalid.
pub fn decode(
    logits: &DenseMap<'_>,
    descriptors: &DenseMap<'_>,
    reliability: Option<&DenseMap<'_>>,
    config: &DecoderConfig,
    original_width: usize,
    original_height: usize,
) -> Result<Features> {
    config.validate()?;
    let grids = std::iter::once(descriptors).chain(reliability);
    for g in grids {
        if (g.height, g.width) != (logits.height, logits.width) {
            return Err(Error::Config(format!(
                "dense map of {}x{} cells does not match the {}x{} logit cells",
                g.width, g.height, logits.width, logits.height
            )));
        }
    }
    if let Some(r) = reliability {
        if r.channels != 1 {
            return Err(Error::Config(format!(
                "reliability map has {} channels, expected 1",
                r.channels
            )));
        }
    }
    let heatmap = heatmap_from_logits(logits)?;
    let detections = detect(&heatmap, config, reliability);
    let dim = descriptors.channels;
    let sx = original_width as f32 / heatmap.width as f32;
    let sy = original_height as f32 / heatmap.height as f32;
    let mut keypoints = Vec::with_capacity(detections.len());
    let mut descs = vec![0.0f32; detections.len() * dim];
    for (d, out) in detections.iter().zip(descs.chunks_exact_mut(dim.max(1))) {
        let (xn, yn) = (d.col as f32 + 0.5, d.row as f32 + 0.5);
        let (u, v) = grid_position(xn, yn);
        descriptors.sample_bilinear(u, v, out);
        let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 0.0 {
            out.iter_mut().for_each(|v| *v /= norm);
        }
        keypoints.push(Keypoint {
            x: xn * sx,
            y: yn * sy,
            score: d.score,
        });
    }
    Ok(Features {
        keypoints,
        descriptors: descs,
        dim,
        width: original_width,
        height: original_height,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Logits of a 2x3-cell grid: every cell strongly "dustbin" except chosen pixels.
    fn logits_with(peaks: &[(usize, usize, f32)], hc: usize, wc: usize) -> Vec<f32> {
        let plane = hc * wc;
        let mut l = vec![0.0f32; LOGIT_CHANNELS * plane];
        for at in 0..plane {
            l[64 * plane + at] = 10.0;
        }
        for &(row, col, v) in peaks {
            let (i, j, r, s) = (row / 8, col / 8, row % 8, col % 8);
            l[(r * 8 + s) * plane + i * wc + j] = v;
        }
        l
    }

    #[test]
    fn softmax_depth_to_space_places_pixels() {
        let (hc, wc) = (2, 3);
        let l = logits_with(&[(9, 20, 12.0)], hc, wc);
        let m = DenseMap::new(65, hc, wc, &l).unwrap();
        let h = heatmap_from_logits(&m).unwrap();
        assert_eq!((h.width, h.height), (24, 16));
        // cell (1, 2): 63 channels at 0, one at 12, dustbin at 10.
        let z = 63.0 + 12f64.exp() + 10f64.exp();
        let expect = (12f64.exp() / z) as f32;
        let got = h.data[9 * 24 + 20];
        assert!((got - expect).abs() < 1e-6, "{got} vs {expect}");
        assert!((h.data[9 * 24 + 21] - (1.0 / z) as f32).abs() < 1e-9);
        let max_i = (0..h.data.len())
            .max_by(|&a, &b| h.data[a].total_cmp(&h.data[b]))
            .unwrap();
        assert_eq!(max_i, 9 * 24 + 20);
    }

    #[test]
    fn nms_threshold_border_topk() {
        let (hc, wc) = (2, 3);
        // Two peaks 2 px apart (the weaker is suppressed at r=2, kept at r=1), one at the border.
        let l = logits_with(
            &[(5, 5, 13.0), (5, 7, 12.5), (12, 17, 12.0), (0, 3, 14.0)],
            hc,
            wc,
        );
        let m = DenseMap::new(65, hc, wc, &l).unwrap();
        let h = heatmap_from_logits(&m).unwrap();
        let mut cfg = DecoderConfig {
            nms_radius: 2,
            threshold: 0.05,
            border: 2,
            max_keypoints: None,
        };
        let got: Vec<_> = detect(&h, &cfg, None)
            .iter()
            .map(|d| (d.row, d.col))
            .collect();
        // (12,17) is alone in its cell (p ~ 0.88); the others share cell (0,0).
        assert_eq!(got, vec![(12, 17), (5, 5)]);
        cfg.nms_radius = 1;
        cfg.border = 0;
        let got: Vec<_> = detect(&h, &cfg, None)
            .iter()
            .map(|d| (d.row, d.col))
            .collect();
        // All four survive a 3x3 NMS, best first.
        assert_eq!(got, vec![(12, 17), (0, 3), (5, 5), (5, 7)]);
        cfg.max_keypoints = Some(2);
        let got: Vec<_> = detect(&h, &cfg, None)
            .iter()
            .map(|d| (d.row, d.col))
            .collect();
        assert_eq!(got, vec![(12, 17), (0, 3)]);
    }

    #[test]
    fn descriptors_are_sampled_at_cell_centres_and_normalised() {
        let (hc, wc, dim) = (2, 3, 2);
        let l = logits_with(&[(12, 4, 12.0)], hc, wc);
        let m = DenseMap::new(65, hc, wc, &l).unwrap();
        // channel 0: u (column index), channel 1: constant 1.
        let mut d = vec![0.0f32; dim * hc * wc];
        for i in 0..hc {
            for j in 0..wc {
                d[i * wc + j] = j as f32;
                d[hc * wc + i * wc + j] = 1.0;
            }
        }
        let dm = DenseMap::new(dim, hc, wc, &d).unwrap();
        let cfg = DecoderConfig::default();
        // Network input 24x16 shown as a 48x32 original: coordinates double.
        let f = decode(&m, &dm, None, &cfg, 48, 32).unwrap();
        assert_eq!(f.len(), 1);
        let k = f.keypoints[0];
        assert_eq!((k.x, k.y), (9.0, 25.0));
        // x = 4.5 in the network image -> u = 4.5/8 - 0.5 = 0.0625.
        let (a, b) = (0.0625f32, 1.0f32);
        let n = (a * a + b * b).sqrt();
        assert!((f.descriptor(0)[0] - a / n).abs() < 1e-6);
        assert!((f.descriptor(0)[1] - b / n).abs() < 1e-6);
    }

    #[test]
    fn mismatched_maps_are_errors() {
        let l = vec![0.0f32; 65 * 2 * 3];
        let m = DenseMap::new(65, 2, 3, &l).unwrap();
        let d = vec![0.0f32; 4 * 2 * 2];
        let dm = DenseMap::new(4, 2, 2, &d).unwrap();
        assert!(decode(&m, &dm, None, &DecoderConfig::default(), 24, 16).is_err());
        assert!(DenseMap::new(65, 2, 2, &l).is_err());
    }
}
