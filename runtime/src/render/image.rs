//! RGBA8 images: PNG input/output, blitting, text labels and grids of views.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use super::RenderError;
use super::font::{ADVANCE, GLYPH_H, GLYPH_W, glyph};

/// An 8-bit RGBA image, row-major from the top-left corner.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub w: u32,
    /// Height in pixels.
    pub h: u32,
    /// `w * h * 4` bytes, RGBA, rows top to bottom.
    pub rgba: Vec<u8>,
}

impl Image {
    /// A `w x h` image filled with one opaque colour.
    pub fn new(w: u32, h: u32, rgb: [u8; 3]) -> Image {
        let n = w as usize * h as usize;
        let mut rgba = Vec::with_capacity(n * 4);
        for _ in 0..n {
            rgba.extend_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
        }
        Image { w, h, rgba }
    }

    /// The RGBA value at `(x, y)`, or `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 4]> {
        if x >= self.w || y >= self.h {
            return None;
        }
        let i = (y as usize * self.w as usize + x as usize) * 4;
        Some([
            self.rgba[i],
            self.rgba[i + 1],
            self.rgba[i + 2],
            self.rgba[i + 3],
        ])
    }

    /// Sets the pixel at `(x, y)` to an opaque colour; does nothing outside the image.
    pub fn set_pixel(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x < 0 || y < 0 || x >= self.w as i64 || y >= self.h as i64 {
            return;
        }
        let i = (y as usize * self.w as usize + x as usize) * 4;
        self.rgba[i..i + 4].copy_from_slice(&[rgb[0], rgb[1], rgb[2], 255]);
    }

    /// Number of pixels whose RGB differs from `rgb`.
    pub fn count_not(&self, rgb: [u8; 3]) -> usize {
        self.rgba.chunks_exact(4).filter(|p| p[..3] != rgb).count()
    }

    /// Copies `src` with its top-left corner at `(x, y)`, clipped to this image.
    pub fn blit(&mut self, src: &Image, x: i64, y: i64) {
        for sy in 0..src.h as i64 {
            let dy = y + sy;
            if dy < 0 || dy >= self.h as i64 {
                continue;
            }
            for sx in 0..src.w as i64 {
                let dx = x + sx;
                if dx < 0 || dx >= self.w as i64 {
                    continue;
                }
                let s = ((sy as usize) * src.w as usize + sx as usize) * 4;
                let d = ((dy as usize) * self.w as usize + dx as usize) * 4;
                self.rgba[d..d + 4].copy_from_slice(&src.rgba[s..s + 4]);
            }
        }
    }

    /// Fills the axis-aligned rectangle `[x, x + w) x [y, y + h)`, clipped to the image.
    pub fn fill_rect(&mut self, x: i64, y: i64, w: u32, h: u32, rgb: [u8; 3]) {
        for yy in y..y + h as i64 {
            for xx in x..x + w as i64 {
                self.set_pixel(xx, yy, rgb);
            }
        }
    }

    /// Draws `text` with the built-in 5x7 font, top-left at `(x, y)`, each font pixel
    /// `scale x scale` image pixels. Newlines start a new line.
    pub fn draw_text(&mut self, x: i64, y: i64, text: &str, rgb: [u8; 3], scale: u32) {
        let s = scale.max(1) as i64;
        let (mut cx, mut cy) = (x, y);
        for c in text.chars() {
            if c == '\n' {
                cx = x;
                cy += (GLYPH_H as i64 + 2) * s;
                continue;
            }
            let rows = glyph(c);
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..GLYPH_W {
                    if bits & (1 << (GLYPH_W - 1 - col)) != 0 {
                        let px = cx + col as i64 * s;
                        let py = cy + r as i64 * s;
                        self.fill_rect(px, py, s as u32, s as u32, rgb);
                    }
                }
            }
            cx += ADVANCE as i64 * s;
        }
    }

    /// Size in pixels `(w, h)` that [`Image::draw_text`] covers for `text` at `scale`.
    pub fn text_size(text: &str, scale: u32) -> (u32, u32) {
        let s = scale.max(1);
        let lines: Vec<&str> = text.split('\n').collect();
        let cols = lines
            .iter()
            .map(|l| l.chars().count() as u32)
            .max()
            .unwrap_or(0);
        let w = if cols == 0 {
            0
        } else {
            (cols * ADVANCE - 1) * s
        };
        let h = (lines.len() as u32 * (GLYPH_H + 2) - 2) * s;
        (w, h)
    }

    /// Encodes the image as an RGBA8 PNG.
    ///
    /// # Errors
    /// [`RenderError::PngEncode`] if the encoder fails (e.g. a zero-sized image).
    pub fn encode_png(&self) -> Result<Vec<u8>, RenderError> {
        let mut out = Vec::new();
        self.write_png(&mut out)
            .map_err(|source| RenderError::PngEncode {
                path: "<memory>".into(),
                source,
            })?;
        Ok(out)
    }

    fn write_png<W: Write>(&self, w: W) -> Result<(), png::EncodingError> {
        let mut enc = png::Encoder::new(w, self.w, self.h);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&self.rgba)?;
        writer.finish()
    }

    /// Writes the image to `path` as an RGBA8 PNG.
    ///
    /// # Errors
    /// [`RenderError::Io`] if the file cannot be created, [`RenderError::PngEncode`] if
    /// encoding or writing fails.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), RenderError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|source| RenderError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let mut bw = BufWriter::new(file);
        self.write_png(&mut bw)
            .map_err(|source| RenderError::PngEncode {
                path: path.display().to_string(),
                source,
            })?;
        bw.flush().map_err(|source| RenderError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads an 8-bit RGB or RGBA PNG (other formats are rejected).
    ///
    /// # Errors
    /// [`RenderError::Io`] if the file cannot be opened, [`RenderError::PngDecode`] for a
    /// malformed file, [`RenderError::UnsupportedPng`] for other colour types or depths.
    pub fn load_png(path: impl AsRef<Path>) -> Result<Image, RenderError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let file = File::open(path).map_err(|source| RenderError::Io {
            path: name.clone(),
            source,
        })?;
        let dec = png::Decoder::new(BufReader::new(file));
        let decode_err = |source| RenderError::PngDecode {
            path: name.clone(),
            source,
        };
        let mut reader = dec.read_info().map_err(decode_err)?;
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| RenderError::UnsupportedPng {
                path: name.clone(),
                what: "image too large".into(),
            })?;
        let mut buf = vec![0; size];
        let info = reader.next_frame(&mut buf).map_err(decode_err)?;
        if info.bit_depth != png::BitDepth::Eight {
            return Err(RenderError::UnsupportedPng {
                path: name,
                what: format!("bit depth {:?}", info.bit_depth),
            });
        }
        let (w, h) = (info.width, info.height);
        let bytes = &buf[..info.buffer_size()];
        let rgba = match info.color_type {
            png::ColorType::Rgba => bytes.to_vec(),
            png::ColorType::Rgb => bytes
                .chunks_exact(3)
                .flat_map(|p| [p[0], p[1], p[2], 255])
                .collect(),
            other => {
                return Err(RenderError::UnsupportedPng {
                    path: name,
                    what: format!("colour type {other:?}"),
                });
            }
        };
        Ok(Image { w, h, rgba })
    }
}

/// Lays out `images` in a grid with `cols` columns (a filmstrip when `cols == images.len()`),
/// `pad` pixels between and around tiles, each tile optionally labelled (top-left, in the
/// built-in font at scale 2, dark text on a light box). Tiles may differ in size; each
/// cell is as large as the largest tile.
pub fn grid(images: &[Image], cols: u32, labels: &[&str], pad: u32, background: [u8; 3]) -> Image {
    if images.is_empty() {
        return Image::new(pad.max(1), pad.max(1), background);
    }
    let cols = cols.clamp(1, images.len() as u32);
    let rows = (images.len() as u32).div_ceil(cols);
    let cw = images.iter().map(|i| i.w).max().unwrap_or(0);
    let ch = images.iter().map(|i| i.h).max().unwrap_or(0);
    let w = cols * cw + (cols + 1) * pad;
    let h = rows * ch + (rows + 1) * pad;
    let mut out = Image::new(w, h, background);
    for (k, img) in images.iter().enumerate() {
        let (c, r) = (k as u32 % cols, k as u32 / cols);
        let x = (pad + c * (cw + pad)) as i64;
        let y = (pad + r * (ch + pad)) as i64;
        out.blit(img, x, y);
        if let Some(label) = labels.get(k).filter(|l| !l.is_empty()) {
            let (tw, th) = Image::text_size(label, 2);
            out.fill_rect(x, y, tw + 8, th + 8, [240, 240, 240]);
            out.draw_text(x + 4, y + 4, label, [20, 20, 20], 2);
        }
    }
    out
}
