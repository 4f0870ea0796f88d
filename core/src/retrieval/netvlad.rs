//! The `netvlad` global descriptor: a user's ONNX model with hloc's NetVLAD interface, an RGB
//! image in and one vector out.
//!
//! - Input: the model's only input, `f32` `[1, 3, H, W]`, RGB in `[0, 1]` (the model applies
//!   its own mean/std normalisation, as hloc's `netvlad` extractor does inside its network).
//!   When the model fixes `H` and `W`, every image is resampled to that size; when they are
//!   free, the longer side is shrunk to `resize_max` (hloc's 1024 for NetVLAD) keeping the
//!   aspect ratio, and never enlarged.
//! - Output: the model's first output, any shape holding one vector (`[1, D]`, `[D]`,
//!   `[1, D, 1, 1]`); it is L2-normalised here, so cosine similarity is a dot product as for
//!   [`super::vlad`].
//!
//! No NetVLAD weights were available where this was written: the plumbing is tested on a tiny
//! model that the tests build (`core/tests/data/tiny_netvlad.py`).

use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::Tensor;

use super::vlad::l2_normalize;
use crate::features::runtime::{open_session, sha256_file};
use crate::features::ModelInfo;
use crate::{Error, Result};

/// Name recorded in maps for descriptors of a [`GlobalNet`].
pub const NETVLAD_NAME: &str = "netvlad";

/// Default longest side given to a model with free input sizes (hloc's NetVLAD `resize_max`).
pub const DEFAULT_GLOBAL_RESIZE_MAX: usize = 1024;

/// Settings of a [`GlobalNet`].
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalNetConfig {
    /// The ONNX model.
    pub model: PathBuf,
    /// Longest side for models with free input sizes (ignored when the model fixes them).
    pub resize_max: usize,
    /// Intra-op threads of the session.
    pub intra_threads: usize,
}

impl GlobalNetConfig {
    /// `model` run on `intra_threads` intra-op threads, with resize_max 1024.
    pub fn new(model: PathBuf, intra_threads: usize) -> Self {
        Self {
            model,
            resize_max: DEFAULT_GLOBAL_RESIZE_MAX,
            intra_threads,
        }
    }
}

/// An RGB image, `f32` channels in `[0, 1]`, planar (`data[c * w * h + y * w + x]`).
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    width: usize,
    height: usize,
    planes: Vec<f32>,
}

impl RgbImage {
    /// Loads a PNG or JPEG file (grey files are replicated into three channels).
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read, [`Error::Invalid`] naming it when it is not
    /// a decodable image.
    pub fn load(path: &Path) -> Result<Self> {
        let img = image::open(path).map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::invalid(path, format!("cannot decode image: {other}")),
        })?;
        Ok(Self::from_rgb8(&img.to_rgb8()))
    }

    /// From an 8-bit RGB buffer.
    pub fn from_rgb8(rgb: &image::RgbImage) -> Self {
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let mut planes = vec![0.0f32; 3 * w * h];
        for (i, px) in rgb.pixels().enumerate() {
            for c in 0..3 {
                planes[c * w * h + i] = f32::from(px.0[c]) / 255.0;
            }
        }
        Self {
            width: w,
            height: h,
            planes,
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// This image resampled to `width` x `height` (triangle filter, per channel).
    fn resized(&self, width: usize, height: usize) -> Self {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let n = self.width * self.height;
        let mut planes = Vec::with_capacity(3 * width * height);
        for c in 0..3 {
            let plane: image::ImageBuffer<image::Luma<f32>, Vec<f32>> =
                image::ImageBuffer::from_raw(
                    self.width as u32,
                    self.height as u32,
                    self.planes[c * n..(c + 1) * n].to_vec(),
                )
                .unwrap_or_else(|| image::ImageBuffer::new(self.width as u32, self.height as u32));
            let out = image::imageops::resize(
                &plane,
                width as u32,
                height as u32,
                image::imageops::FilterType::Triangle,
            );
            planes.extend_from_slice(out.as_raw());
        }
        Self {
            width,
            height,
            planes,
        }
    }
}

/// The size an image of `w x h` is given to a model whose input sides are `fixed` (when
/// known), else shrunk so that the longer side is at most `resize_max`.
pub fn global_input_size(
    w: usize,
    h: usize,
    fixed: Option<(usize, usize)>,
    resize_max: usize,
) -> (usize, usize) {
    if let Some(size) = fixed {
        return size;
    }
    let long = w.max(h);
    if long <= resize_max {
        return (w, h);
    }
    let s = resize_max as f64 / long as f64;
    let side = |v: usize| ((v as f64 * s).round() as usize).max(1);
    (side(w), side(h))
}

/// A global-descriptor network ready to run.
pub struct GlobalNet {
    config: GlobalNetConfig,
    session: Session,
    input: String,
    fixed: Option<(usize, usize)>,
    info: ModelInfo,
}

impl std::fmt::Debug for GlobalNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GlobalNet")
            .field("config", &self.config)
            .field("input", &self.input)
            .field("fixed", &self.fixed)
            .field("info", &self.info)
            .finish_non_exhaustive()
    }
}

impl GlobalNet {
    /// Opens the model and checks its interface: one input `[1, 3, H, W]`, at least one output.
    ///
    /// # Errors
    /// [`Error::Config`] for zero threads or a `resize_max` of 0; [`Error::Model`] naming the
    /// file when it is missing, not ONNX, or has another interface.
    pub fn new(config: &GlobalNetConfig) -> Result<Self> {
        if config.resize_max == 0 || config.intra_threads == 0 {
            return Err(Error::Config(
                "global model: resize_max and intra_threads must be at least 1".into(),
            ));
        }
        let path = &config.model;
        let session = open_session(path, config.intra_threads)?;
        let bad = |m: String| Error::model(path, format!("not a NetVLAD-style model: {m}"));
        let inputs = session.inputs();
        if inputs.len() != 1 {
            let names: Vec<&str> = inputs.iter().map(|o| o.name()).collect();
            return Err(bad(format!(
                "it has inputs {names:?}, expected one RGB image input [1, 3, H, W]"
            )));
        }
        if session.outputs().is_empty() {
            return Err(bad("it has no output".into()));
        }
        let input = inputs[0].name().to_owned();
        let shape: Vec<i64> = inputs[0]
            .dtype()
            .tensor_shape()
            .map(|s| s.to_vec())
            .ok_or_else(|| bad(format!("input `{input}` is not a tensor")))?;
        let batch_ok = shape.first().is_some_and(|&b| b == 1 || b < 0);
        if shape.len() != 4 || !batch_ok || shape[1] != 3 {
            return Err(bad(format!(
                "input `{input}` has shape {shape:?}, expected [1, 3, H, W] (RGB)"
            )));
        }
        let fixed = (shape[2] > 0 && shape[3] > 0).then(|| (shape[3] as usize, shape[2] as usize));
        let info = ModelInfo {
            name: NETVLAD_NAME.to_owned(),
            sha256: sha256_file(path)?,
            path: path.clone(),
        };
        tracing::debug!(model = %path.display(), sha256 = %info.sha256, ?fixed, "global model loaded");
        Ok(Self {
            config: config.clone(),
            session,
            input,
            fixed,
            info,
        })
    }

    /// The model's identity (name `netvlad`, sha256 of the file, path).
    pub fn model(&self) -> &ModelInfo {
        &self.info
    }

    /// The L2-normalised global descriptor of `image`.
    ///
    /// # Errors
    /// [`Error::Model`] naming the model when inference fails or the output is not one finite,
    /// non-zero `f32` vector.
    pub fn describe(&mut self, image: &RgbImage) -> Result<Vec<f32>> {
        let (w, h) = global_input_size(
            image.width(),
            image.height(),
            self.fixed,
            self.config.resize_max,
        );
        let net = image.resized(w, h);
        let path = &self.info.path;
        let tensor = Tensor::from_array(([1usize, 3, h, w], net.planes))
            .map_err(|e| Error::model(path, format!("cannot build the input tensor: {e}")))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => tensor])
            .map_err(|e| Error::model(path, format!("inference failed on a {w}x{h} image: {e}")))?;
        let (shape, data) = outputs[0].try_extract_tensor::<f32>().map_err(|e| {
            Error::model(path, format!("the first output is not a float tensor: {e}"))
        })?;
        let dims: Vec<i64> = shape.to_vec();
        let one_vector = dims.iter().filter(|&&d| d != 1).count() <= 1;
        if data.is_empty() || !one_vector {
            return Err(Error::model(
                path,
                format!("the first output has shape {dims:?}, expected one vector ([1, D])"),
            ));
        }
        if data.iter().any(|v| !v.is_finite()) || data.iter().all(|&v| v == 0.0) {
            return Err(Error::model(
                path,
                format!("the descriptor of a {w}x{h} image is zero or not finite"),
            ));
        }
        let mut v = data.to_vec();
        l2_normalize(&mut v);
        Ok(v)
    }

    /// Loads the image at `path` and describes it.
    ///
    /// # Errors
    /// As [`RgbImage::load`] and [`GlobalNet::describe`].
    pub fn describe_path(&mut self, path: &Path) -> Result<Vec<f32>> {
        let image = RgbImage::load(path)?;
        self.describe(&image)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_size_keeps_small_images_and_shrinks_large_ones() {
        assert_eq!(global_input_size(640, 480, None, 1024), (640, 480));
        assert_eq!(global_input_size(4032, 3024, None, 1024), (1024, 768));
        assert_eq!(global_input_size(3024, 4032, None, 1024), (768, 1024));
        assert_eq!(
            global_input_size(4032, 3024, Some((224, 224)), 1024),
            (224, 224)
        );
    }

    #[test]
    fn rgb_planes_and_resampling() {
        let mut buf = image::RgbImage::new(4, 2);
        for p in buf.pixels_mut() {
            p.0 = [255, 0, 51];
        }
        let img = RgbImage::from_rgb8(&buf);
        assert_eq!((img.width(), img.height()), (4, 2));
        assert_eq!(img.planes[0], 1.0);
        assert_eq!(img.planes[8], 0.0);
        assert!((img.planes[16] - 0.2).abs() < 1e-6);
        let small = img.resized(2, 1);
        assert_eq!(small.planes.len(), 6);
        assert!((small.planes[0] - 1.0).abs() < 1e-6 && (small.planes[5] - 0.2).abs() < 1e-6);
    }

    #[test]
    fn missing_model_names_the_file() {
        let cfg = GlobalNetConfig::new(PathBuf::from("/nonexistent/netvlad.onnx"), 1);
        let msg = GlobalNet::new(&cfg).unwrap_err().to_string();
        assert!(msg.contains("/nonexistent/netvlad.onnx"), "{msg}");
    }
}
