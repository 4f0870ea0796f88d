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
        Ok((w, h, pixels))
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

/// An AprilTag detector (one per thread: the C detector is not shareable).
pub struct TagDetector {
    detector: Detector,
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
        let mut detector = DetectorBuilder::new()
            .add_family_bits(config.family.family(), config.max_hamming)
            .build()
            .map_err(|e| Error::Config(format!("AprilTag detector: {e}")))?;
        detector.set_decimation(config.decimate);
        detector.set_refine_edges(config.refine_edges);
        detector.set_sigma(config.sigma);
        detector.set_thread_number(config.threads);
        Ok(Self { detector, config })
    }

    /// The settings.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Detects tags in an 8-bit grey image (row-major, `width * height` bytes), sorted by id
    /// then by centre (deterministic).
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
        let mut img = Image::zeros_with_stride(width, height, width)
            .map_err(|e| Error::Config(format!("AprilTag image buffer: {e}")))?;
        img.as_slice_mut().copy_from_slice(pixels);
        let mut out: Vec<TagDetection> = self
            .detector
            .detect(&img)
            .iter()
            .map(|d| TagDetection {
                id: d.id() as u32,
                corners: d.corners(),
                center: d.center(),
                hamming: d.hamming() as u32,
                decision_margin: d.decision_margin(),
            })
            .collect();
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

#[cfg(test)]
mod tests {
    use super::*;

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
