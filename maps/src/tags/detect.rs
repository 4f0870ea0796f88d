//! AprilTag detection in images through the `apriltag` crate (the AprilTag 3 C library, bundled
//! by `apriltag-sys`).
//!
//! Corners are returned exactly as the library reports them (`apriltag_detection_t::p`), which
//! is already COLMAP's pixel convention: the centre of the top-left pixel is at (0.5, 0.5) (the
//! library maps decimated coordinates back with `(p - 0.5) * decimate + 0.5`). Order: for an
//! upright tag seen from the front, bottom-left, bottom-right, top-right, top-left (counter-
//! clockwise in the image, the order of `world/tags.csv`).
//!
//! Settings ([`DetectorConfig`]): `decimate` (`quad_decimate`, default 1: full resolution; 2
//! halves the cost of quad finding on large images but loses small tags), `refine_edges`
//! (default on: snaps each quad edge to the strongest gradient nearby, which is what keeps
//! corners sub-pixel on sharp images; the AprilTag library's own test data was produced with
//! it off), `sigma` (Gaussian blur before quad detection, default 0), `max_hamming` (bits
//! corrected, default 1; 2 or more raises false positives on tag36h11 noticeably).
//!
//! Low-light pass (`low_light_sigma`, default 0.8): every image is searched a second time as a
//! contrast-normalised copy ([`normalise_contrast`]: the 1st..99th percentile grey levels
//! stretched onto 0..255) with that quad blur; its detections of ids the first pass missed are
//! added. Dark, noisy frames (night: tags at a median 22 grey levels of contrast under a noise
//! of 6-11 levels) defeat the plain pass: unblurred, the noise breaks the black square's outline
//! into many components, and blurred but not stretched, the dark tiles fall under the
//! library's `min_white_black_diff` (5 levels) and are marked "unknown". Sharp, bright images
//! lose nothing (the first pass is unchanged and keeps its detections).
//!
//! JPEG decoding ([`GreyDecoder`]): the `image` crate by default; `apriltag` uses the AprilTag
//! library's own baseline decoder (`pjpeg`, compiled into `apriltag-sys`), the one its test
//! data was made with. The two differ by about 0.7 grey levels per pixel on the library's
//! test photos, enough to lose one grazing tag of 47 (see docs/ARCHITECTURE.md, figure 4).

use std::path::Path;

use apriltag::{Detector, DetectorBuilder, Family, Image};
use serde::{Deserialize, Serialize};

use reloc_pdr_core::{Error, Result};

/// AprilTag families the detector knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TagFamily {
    /// tag36h11 (the default; the simulator's tags).
    Tag36h11,
    /// tag25h9.
    Tag25h9,
    /// tag16h5.
    Tag16h5,
    /// tagStandard41h12.
    TagStandard41h12,
    /// tagStandard52h13.
    TagStandard52h13,
    /// tagCircle21h7.
    TagCircle21h7,
    /// tagCircle49h12.
    TagCircle49h12,
    /// tagCustom48h12.
    TagCustom48h12,
}

impl TagFamily {
    /// Every family, in the order of [`TagFamily::name`]'s list.
    pub const ALL: [TagFamily; 8] = [
        TagFamily::Tag36h11,
        TagFamily::Tag25h9,
        TagFamily::Tag16h5,
        TagFamily::TagStandard41h12,
        TagFamily::TagStandard52h13,
        TagFamily::TagCircle21h7,
        TagFamily::TagCircle49h12,
        TagFamily::TagCustom48h12,
    ];

    /// The AprilTag library's name (`tag36h11`, ...).
    pub fn name(self) -> &'static str {
        match self {
            TagFamily::Tag36h11 => "tag36h11",
            TagFamily::Tag25h9 => "tag25h9",
            TagFamily::Tag16h5 => "tag16h5",
            TagFamily::TagStandard41h12 => "tagStandard41h12",
            TagFamily::TagStandard52h13 => "tagStandard52h13",
            TagFamily::TagCircle21h7 => "tagCircle21h7",
            TagFamily::TagCircle49h12 => "tagCircle49h12",
            TagFamily::TagCustom48h12 => "tagCustom48h12",
        }
    }

    /// Parses a family name (case-insensitive).
    ///
    /// # Errors
    /// [`Error::Config`] listing the known names.
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(name.trim()))
            .ok_or_else(|| {
                let known: Vec<&str> = Self::ALL.iter().map(|f| f.name()).collect();
                Error::Config(format!(
                    "unknown tag family `{name}` (known: {})",
                    known.join(", ")
                ))
            })
    }

    fn family(self) -> Family {
        match self {
            TagFamily::Tag36h11 => Family::tag_36h11(),
            TagFamily::Tag25h9 => Family::tag_25h9(),
            TagFamily::Tag16h5 => Family::tag_16h5(),
            TagFamily::TagStandard41h12 => Family::tag_standard_41h12(),
            TagFamily::TagStandard52h13 => Family::tag_standard_52h13(),
            TagFamily::TagCircle21h7 => Family::tag_circle_21h7(),
            TagFamily::TagCircle49h12 => Family::tag_circle_49h12(),
            TagFamily::TagCustom48h12 => Family::tag_custom_48h12(),
        }
    }
}

/// How image files are turned into grey pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum GreyDecoder {
    /// The `image` crate (PNG, JPEG), luma conversion.
    #[default]
    ImageCrate,
    /// JPEG through the AprilTag library's baseline decoder; other formats through the
    /// `image` crate.
    AprilTag,
}

/// Decodes a JPEG with the AprilTag library's `pjpeg` baseline decoder into grey pixels.
fn decode_jpeg_apriltag(path: &Path) -> Result<(usize, usize, Vec<u8>)> {
    use std::os::raw::{c_char, c_int, c_void};
    extern "C" {
        // Declared in the bundled common/pjpeg.h and compiled into apriltag-sys's static
        // library, but not in its pre-generated bindings.
        fn pjpeg_create_from_file(
            path: *const c_char,
            flags: u32,
            error: *mut c_int,
        ) -> *mut c_void;
        fn pjpeg_to_u8_baseline(pj: *mut c_void) -> *mut apriltag_sys::image_u8_t;
        fn pjpeg_destroy(pj: *mut c_void);
    }
    // The leading fields of pjpeg.h's `struct pjpeg` and `struct pjpeg_component`:
    // `pjpeg_to_u8_baseline` asserts (aborts the process) on a decode without components or
    // with a first component smaller than the image, so both are checked here first.
    #[repr(C)]
    struct PjpegHeader {
        error: c_int,
        width: u32,
        height: u32,
        ncomponents: c_int,
        components: *const PjpegComponentHeader,
    }
    #[repr(C)]
    struct PjpegComponentHeader {
        width: u32,
        height: u32,
        stride: u32,
        data: *const u8,
    }
    let bad = |m: String| Error::invalid(path, m);
    let c_path = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
        .map_err(|_| bad("path contains a NUL byte".into()))?;
    if !path.is_file() {
        return Err(bad("no such image file".into()));
    }
    // SAFETY: c_path is a valid NUL-terminated string for the call; a non-null pjpeg starts
    // with the fields of `PjpegHeader` (pjpeg.h) and `components` points at `ncomponents`
    // components when `ncomponents > 0`; it is decoded once and destroyed once; the image is read within width/height/stride and then
    // destroyed.
    unsafe {
        let mut err: c_int = 0;
        let pj = pjpeg_create_from_file(c_path.as_ptr(), 0, &mut err);
        if pj.is_null() || err != 0 {
            if !pj.is_null() {
                pjpeg_destroy(pj);
            }
            return Err(bad(format!(
                "AprilTag JPEG decoder failed (pjpeg error {err})"
            )));
        }
        let header = &*(pj as *const PjpegHeader);
        let first = if header.ncomponents > 0 && !header.components.is_null() {
            Some(&*header.components)
        } else {
            None
        };
        let decodable = header.error == 0
            && header.width > 0
            && header.height > 0
            && first.is_some_and(|c| {
                c.width >= header.width && c.height >= header.height && !c.data.is_null()
            });
        if !decodable {
            pjpeg_destroy(pj);
            return Err(bad(
                "AprilTag JPEG decoder found no image data (not a baseline JPEG?)".into(),
            ));
        }
        let im = pjpeg_to_u8_baseline(pj);
        pjpeg_destroy(pj);
        if im.is_null() {
            return Err(bad("AprilTag JPEG decoder produced no image".into()));
        }
        Ok(take_image_u8(im))
    }
}

/// Loads an image file as 8-bit grey `(width, height, pixels)`.
///
/// # Errors
/// [`Error::Invalid`] naming the file.
pub fn load_grey(path: &Path, decoder: GreyDecoder) -> Result<(usize, usize, Vec<u8>)> {
    let is_jpeg = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("jpeg"));
    if decoder == GreyDecoder::AprilTag && is_jpeg {
        return decode_jpeg_apriltag(path);
    }
    let grey = image::open(path)
        .map_err(|e| Error::invalid(path, format!("cannot decode image: {e}")))?
        .to_luma8();
    let (w, h) = (grey.width() as usize, grey.height() as usize);
    Ok((w, h, grey.into_raw()))
}

/// Detector settings (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DetectorConfig {
    /// Tag family.
    pub family: TagFamily,
    /// `quad_decimate` (>= 1).
    pub decimate: f32,
    /// Edge refinement.
    pub refine_edges: bool,
    /// Gaussian blur sigma before quad detection (0: none).
    pub sigma: f32,
    /// Bits corrected (0-3).
    pub max_hamming: usize,
    /// Detector threads per image (1: images are processed in parallel instead).
    pub threads: u8,
    /// Image file decoding.
    pub decoder: GreyDecoder,
    /// Quad blur of the second, contrast-normalised pass (0: no second pass).
    #[serde(default = "default_low_light_sigma")]
    pub low_light_sigma: f32,
}

fn default_low_light_sigma() -> f32 {
    0.8
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            family: TagFamily::Tag36h11,
            decimate: 1.0,
            refine_edges: true,
            sigma: 0.0,
            max_hamming: 1,
            threads: 1,
            decoder: GreyDecoder::ImageCrate,
            low_light_sigma: default_low_light_sigma(),
        }
    }
}

impl DetectorConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::Config`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.decimate.is_finite() && self.decimate >= 1.0) {
            return Err(Error::Config(format!(
                "tag detector decimate must be >= 1, got {}",
                self.decimate
            )));
        }
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(Error::Config(format!(
                "tag detector sigma must be >= 0, got {}",
                self.sigma
            )));
        }
        if !(self.low_light_sigma.is_finite() && self.low_light_sigma >= 0.0) {
            return Err(Error::Config(format!(
                "tag detector low_light_sigma must be >= 0, got {}",
                self.low_light_sigma
            )));
        }
        if self.max_hamming > 3 {
            return Err(Error::Config(format!(
                "tag detector max_hamming must be 0..=3, got {}",
                self.max_hamming
            )));
        }
        if self.threads == 0 {
            return Err(Error::Config("tag detector threads must be >= 1".into()));
        }
        Ok(())
    }
}

/// One detected tag in one image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TagDetection {
    /// Tag id within its family.
    pub id: u32,
    /// Corners in pixels (COLMAP convention), detector order.
    pub corners: [[f64; 2]; 4],
    /// Centre in pixels.
    pub center: [f64; 2],
    /// Bits corrected.
    pub hamming: u32,
    /// The library's decision margin (higher is more confident).
    pub decision_margin: f32,
}

/// The 1st and 99th percentile grey levels of `pixels` stretched onto 0..255 (clipped
/// outside); an image whose two levels are equal comes back unchanged.
pub fn normalise_contrast(pixels: &[u8]) -> Vec<u8> {
    let mut histogram = [0usize; 256];
    for &p in pixels {
        histogram[p as usize] += 1;
    }
    let level_at = |fraction: f64| {
        let target = (fraction * pixels.len() as f64).ceil().max(1.0) as usize;
        let mut seen = 0;
        histogram
            .iter()
            .position(|&n| {
                seen += n;
                seen >= target
            })
            .unwrap_or(255) as f64
    };
    let (lo, hi) = (level_at(0.01), level_at(0.99));
    if hi <= lo {
        return pixels.to_vec();
    }
    let gain = 255.0 / (hi - lo);
    pixels
        .iter()
        .map(|&p| ((p as f64 - lo) * gain).round().clamp(0.0, 255.0) as u8)
        .collect()
}

/// An AprilTag detector (one per thread: the C detector is not shareable).
pub struct TagDetector {
    detector: Detector,
    /// The low-light pass's detector (quad blur `low_light_sigma`), when enabled.
    low_light: Option<Detector>,
    config: DetectorConfig,
}

impl std::fmt::Debug for TagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TagDetector")
            .field("config", &self.config)
            .finish()
    }
}

impl TagDetector {
    /// A detector with these settings.
    ///
    /// # Errors
    /// [`Error::Config`] for settings out of range or when the library refuses them.
    pub fn new(config: DetectorConfig) -> Result<Self> {
        config.validate()?;
        let build = |sigma: f32| -> Result<Detector> {
            let mut detector = DetectorBuilder::new()
                .add_family_bits(config.family.family(), config.max_hamming)
                .build()
                .map_err(|e| Error::Config(format!("AprilTag detector: {e}")))?;
            detector.set_decimation(config.decimate);
            detector.set_refine_edges(config.refine_edges);
            detector.set_sigma(sigma);
            detector.set_thread_number(config.threads);
            Ok(detector)
        };
        let detector = build(config.sigma)?;
        let low_light = if config.low_light_sigma > 0.0 {
            Some(build(config.low_light_sigma)?)
        } else {
            None
        };
        Ok(Self {
            detector,
            low_light,
            config,
        })
    }

    /// The settings.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Detects tags in an 8-bit grey image (row-major, `width * height` bytes): the plain
    /// pass, then the low-light pass for the ids it missed (module docs); sorted by id then by
    /// centre (deterministic).
    ///
    /// # Errors
    /// [`Error::Config`] when the buffer does not match the size.
    pub fn detect_gray(
        &mut self,
        width: usize,
        height: usize,
        pixels: &[u8],
    ) -> Result<Vec<TagDetection>> {
        if width == 0 || height == 0 || pixels.len() != width * height {
            return Err(Error::Config(format!(
                "grey image of {width} x {height} needs {} bytes, got {}",
                width * height,
                pixels.len()
            )));
        }
        let mut out = run_detector(&mut self.detector, width, height, pixels)?;
        if let Some(low_light) = self.low_light.as_mut() {
            let normalised = normalise_contrast(pixels);
            let extra = run_detector(low_light, width, height, &normalised)?;
            let missed: Vec<TagDetection> = extra
                .into_iter()
                .filter(|d| out.iter().all(|o| o.id != d.id))
                .collect();
            out.extend(missed);
        }
        out.sort_by(|a, b| {
            a.id.cmp(&b.id)
                .then(a.center[1].total_cmp(&b.center[1]))
                .then(a.center[0].total_cmp(&b.center[0]))
        });
        Ok(out)
    }

    /// Loads an image file (PNG or JPEG, converted to grey, decoded as `config.decoder`
    /// says) and detects tags in it.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the file when it cannot be read or decoded.
    pub fn detect_file(&mut self, path: &Path) -> Result<Vec<TagDetection>> {
        let (w, h, pixels) = load_grey(path, self.config.decoder)?;
        self.detect_gray(w, h, &pixels)
    }
}

/// One pass of the C detector over a grey image (size already checked).
fn run_detector(
    detector: &mut Detector,
    width: usize,
    height: usize,
    pixels: &[u8],
) -> Result<Vec<TagDetection>> {
    let mut img = Image::zeros_with_stride(width, height, width)
        .map_err(|e| Error::Config(format!("AprilTag image buffer: {e}")))?;
    img.as_slice_mut().copy_from_slice(pixels);
    Ok(detector
        .detect(&img)
        .iter()
        .map(|d| TagDetection {
            id: d.id() as u32,
            corners: d.corners(),
            center: d.center(),
            hamming: d.hamming() as u32,
            decision_margin: d.decision_margin(),
        })
        .collect())
}

/// Detects tags in many image files in parallel (rayon, one detector per worker), results in
/// the order of `paths`.
///
/// # Errors
/// The first file that cannot be read, or bad settings.
pub fn detect_files<P: AsRef<Path> + Sync>(
    paths: &[P],
    config: &DetectorConfig,
) -> Result<Vec<Vec<TagDetection>>> {
    use rayon::prelude::*;
    config.validate()?;
    paths
        .par_iter()
        .map_init(
            || TagDetector::new(*config),
            |det, p| match det {
                Ok(d) => d.detect_file(p.as_ref()),
                Err(e) => Err(Error::Config(e.to_string())),
            },
        )
        .collect()
}

/// Copies an AprilTag `image_u8` into `(width, height, row-major pixels)` and frees it.
///
/// # Safety
/// `im` must be a valid, non-null image owned by the caller; it is freed here.
unsafe fn take_image_u8(im: *mut apriltag_sys::image_u8_t) -> (usize, usize, Vec<u8>) {
    let (w, h, stride) = (
        (*im).width as usize,
        (*im).height as usize,
        (*im).stride as usize,
    );
    let mut pixels = Vec::with_capacity(w * h);
    for y in 0..h {
        pixels.extend_from_slice(std::slice::from_raw_parts((*im).buf.add(y * stride), w));
    }
    apriltag_sys::image_u8_destroy(im);
    (w, h, pixels)
}

/// The tag36h11 bitmap of tag `id` as the AprilTag library draws it (`n` x `n` modules with the
/// white border, row 0 at the top; 0 black, 255 white), or `None` for an id outside the family.
pub fn tag36h11_bitmap(id: u32) -> Option<(usize, Vec<u8>)> {
    extern "C" {
        // Declared in the bundled apriltag.h and compiled into apriltag-sys's static library,
        // but missing from its pre-generated bindings.
        fn apriltag_to_image(
            fam: *mut apriltag_sys::apriltag_family_t,
            idx: std::os::raw::c_int,
        ) -> *mut apriltag_sys::image_u8_t;
    }
    // SAFETY: tag36h11_create returns a valid, owned family; `id` is checked against its code
    // count before apriltag_to_image (which asserts it); the returned image is copied and freed
    // by take_image_u8, the family with tag36h11_destroy.
    unsafe {
        let fam = apriltag_sys::tag36h11_create();
        if fam.is_null() {
            return None;
        }
        let result = if id < (*fam).ncodes {
            let im = apriltag_to_image(fam, id as std::os::raw::c_int);
            if im.is_null() {
                None
            } else {
                let (w, h, pixels) = take_image_u8(im);
                (w == h).then_some((w, pixels))
            }
        } else {
            None
        };
        apriltag_sys::tag36h11_destroy(fam);
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bitmap_has_white_border_and_black_ring() {
        let (n, px) = tag36h11_bitmap(0).expect("tag 0");
        assert_eq!(n, 10);
        assert!(px[0..10].iter().all(|&p| p == 255), "top white border");
        assert!(px[10 + 1..10 + 9].iter().all(|&p| p == 0), "black ring");
        let (_, other) = tag36h11_bitmap(1).expect("tag 1");
        assert_ne!(px, other);
        assert!(tag36h11_bitmap(100_000).is_none());
    }

    /// A night frame in miniature: tag `id` of `module` px per module at (`x0`, `y0`) on a dark
    /// wall, black 12 and white 34 grey levels (the wall 30), Gaussian noise of `noise` levels
    /// (deterministic from `seed`).
    fn dark_tag_image(id: u32, module: usize, noise: f64, seed: u64) -> (usize, usize, Vec<u8>) {
        let (w, h, x0, y0) = (120usize, 100usize, 37usize, 29usize);
        let (n, bits) = tag36h11_bitmap(id).expect("a tag36h11 id");
        assert_eq!(n, 10);
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
        let mut uniform = move || {
            // SplitMix64.
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pixels = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (mx, my) = (x.wrapping_sub(x0) / module, y.wrapping_sub(y0) / module);
                let level = if x >= x0 && y >= y0 && mx < 10 && my < 10 {
                    if bits[my * 10 + mx] > 127 {
                        34.0
                    } else {
                        12.0
                    }
                } else {
                    30.0
                };
                // Box-Muller.
                let (u1, u2) = (uniform().max(1e-12), uniform());
                let z = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
                pixels.push((level + noise * z).round().clamp(0.0, 255.0) as u8);
            }
        }
        (w, h, pixels)
    }

    #[test]
    fn low_light_pass_finds_dark_noisy_tags() {
        let plain = DetectorConfig {
            low_light_sigma: 0.0,
            ..DetectorConfig::default()
        };
        let (mut without, mut with) = (
            TagDetector::new(plain).expect("detector"),
            TagDetector::new(DetectorConfig::default()).expect("detector"),
        );
        let (mut found_without, mut found_with) = (0, 0);
        for seed in 0..10 {
            let (w, h, px) = dark_tag_image(7, 3, 7.0, seed);
            let a = without.detect_gray(w, h, &px).expect("detect");
            let b = with.detect_gray(w, h, &px).expect("detect");
            found_without += a.iter().filter(|d| d.id == 7).count();
            found_with += b.iter().filter(|d| d.id == 7).count();
            assert!(b.iter().all(|d| d.id == 7), "{b:?}");
            // The tag spans 37..67 x 29..59 px: centre (52, 44) in COLMAP pixels.
            for d in &b {
                let off = (d.center[0] - 52.0).hypot(d.center[1] - 44.0);
                assert!(
                    off < 1.0,
                    "seed {seed}: centre {:?} is {off:.2} px off",
                    d.center
                );
            }
        }
        // Measured: 3 and 10 of 10.
        assert_eq!(found_with, 10, "low-light pass");
        assert!(found_without <= 5, "plain pass found {found_without} of 10");
    }

    #[test]
    fn contrast_is_stretched_between_percentiles() {
        let dark: Vec<u8> = (0..1000).map(|i| 10 + (i % 41) as u8).collect();
        let out = normalise_contrast(&dark);
        assert_eq!(out.iter().min(), Some(&0));
        assert_eq!(out.iter().max(), Some(&255));
        // Levels 10..=50: the first 41 pixels are one of each, in order; the map keeps order.
        assert!(
            out[..41].windows(2).all(|p| p[0] <= p[1]),
            "{:?}",
            &out[..41]
        );
        assert_eq!(normalise_contrast(&[7u8; 50]), vec![7u8; 50]);
        let bad = DetectorConfig {
            low_light_sigma: f32::NAN,
            ..DetectorConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn family_names_parse() {
        assert_eq!(TagFamily::parse("tag36h11").ok(), Some(TagFamily::Tag36h11));
        assert_eq!(
            TagFamily::parse("TAGSTANDARD41H12").ok(),
            Some(TagFamily::TagStandard41h12)
        );
        let e = TagFamily::parse("tag99").expect_err("unknown");
        assert!(e.to_string().contains("tag36h11"), "{e}");
    }

    #[test]
    fn bad_settings_are_refused() {
        let c = DetectorConfig {
            decimate: 0.5,
            ..DetectorConfig::default()
        };
        assert!(TagDetector::new(c).is_err());
        let c = DetectorConfig {
            max_hamming: 4,
            ..DetectorConfig::default()
        };
        assert!(c.validate().is_err());
        let mut d = TagDetector::new(DetectorConfig::default()).expect("detector");
        assert!(d.detect_gray(10, 10, &[0u8; 99]).is_err());
    }

    #[test]
    fn blank_image_has_no_detection() {
        let mut d = TagDetector::new(DetectorConfig::default()).expect("detector");
        let found = d
            .detect_gray(64, 48, &vec![128u8; 64 * 48])
            .expect("detect");
        assert!(found.is_empty());
    }

    #[test]
    fn unreadable_file_names_the_file() {
        let mut d = TagDetector::new(DetectorConfig::default()).expect("detector");
        let e = d
            .detect_file(Path::new("/nonexistent/x.png"))
            .expect_err("missing");
        assert!(e.to_string().contains("/nonexistent/x.png"), "{e}");
        let e =
            load_grey(Path::new("/nonexistent/x.jpg"), GreyDecoder::AprilTag).expect_err("missing");
        assert!(e.to_string().contains("/nonexistent/x.jpg"), "{e}");
        let dir = tempfile::tempdir().expect("tmp");
        let p = dir.path().join("broken.jpg");
        std::fs::write(&p, b"not a jpeg").expect("write");
        assert!(load_grey(&p, GreyDecoder::AprilTag).is_err());
        assert!(load_grey(&p, GreyDecoder::ImageCrate).is_err());
    }
}
