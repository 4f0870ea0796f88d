//! Grey-level images for the feature networks: `f32` intensities in `[0, 1]`, row-major.

use std::path::Path;

use crate::{Error, Result};

/// A grey image, intensities in `[0, 1]`, row-major (`data[y * width + x]`).
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl GrayImage {
    /// An image from its pixels (`data.len() == width * height`, both at least 1).
    ///
    /// # Errors
    /// [`Error::Config`] when the sizes disagree or the image is empty.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if width == 0 || height == 0 || data.len() != width * height {
            return Err(Error::Config(format!(
                "image of {width}x{height} pixels cannot hold {} values",
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Loads a PNG or JPEG file and converts it to grey (the `image` crate's luma conversion).
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read, [`Error::Invalid`] naming it when it is not
    /// a decodable image.
    pub fn load(path: &Path) -> Result<Self> {
        let img = image::open(path).map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::invalid(path, format!("cannot decode image: {other}")),
        })?;
        let luma = img.to_luma8();
        let (w, h) = luma.dimensions();
        let data = luma
            .as_raw()
            .iter()
            .map(|&v| f32::from(v) / 255.0)
            .collect();
        Self::new(w as usize, h as usize, data)
            .map_err(|_| Error::invalid(path, "image has no pixels"))
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixels, row-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The intensity at column `x`, row `y` (panics out of range, like slice indexing).
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// This image resampled to `width` x `height` with a triangle (bilinear, antialiased when
    /// shrinking) filter. Returns a copy when the size is unchanged.
    pub fn resized(&self, width: usize, height: usize) -> Self {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let buf: image::ImageBuffer<image::Luma<f32>, Vec<f32>> =
            image::ImageBuffer::from_raw(self.width as u32, self.height as u32, self.data.clone())
                .unwrap_or_else(|| image::ImageBuffer::new(self.width as u32, self.height as u32));
        let out = image::imageops::resize(
            &buf,
            width.max(1) as u32,
            height.max(1) as u32,
            image::imageops::FilterType::Triangle,
        );
        Self {
            width: width.max(1),
            height: height.max(1),
            data: out.into_raw(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_wrong_sizes() {
        assert!(GrayImage::new(2, 2, vec![0.0; 3]).is_err());
        assert!(GrayImage::new(0, 2, vec![]).is_err());
        assert_eq!(GrayImage::new(2, 1, vec![0.0, 1.0]).unwrap().at(1, 0), 1.0);
    }

    #[test]
    fn load_png_and_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("g.png");
        let img = image::GrayImage::from_fn(3, 2, |x, y| image::Luma([(x * 100 + y * 10) as u8]));
        img.save(&p).unwrap();
        let g = GrayImage::load(&p).unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        assert!((g.at(2, 1) - 210.0 / 255.0).abs() < 1e-6);

        let bad = dir.path().join("bad.jpg");
        std::fs::write(&bad, b"not a jpeg").unwrap();
        let msg = GrayImage::load(&bad).unwrap_err().to_string();
        assert!(msg.contains("bad.jpg"), "{msg}");
        let msg = GrayImage::load(&dir.path().join("missing.png"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("missing.png"), "{msg}");
    }

    #[test]
    fn resize_keeps_constant_images_constant() {
        let g = GrayImage::new(8, 6, vec![0.25; 48]).unwrap();
        let r = g.resized(4, 3);
        assert_eq!((r.width(), r.height()), (4, 3));
        assert!(r.data().iter().all(|&v| (v - 0.25).abs() < 1e-6));
    }
}
