//! A tiny self-contained plotting module: bar charts and histograms drawn into RGB images and
//! written as PNG (with the `png` crate). Text uses a built-in 3x5 pixel font (upper-case
//! letters, digits and a few signs; lower case is drawn as upper case).

use std::io::Write;
use std::path::Path;

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Colours for successive series.
pub const PALETTE: [Rgb; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];
const WHITE: Rgb = [255, 255, 255];
const BLACK: Rgb = [0, 0, 0];
const GREY: Rgb = [200, 200, 200];

/// An RGB8 image.
#[derive(Clone, Debug, PartialEq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

/// Errors writing a PNG.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Creating or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("PNG encoding: {0}")]
    Png(#[from] png::EncodingError),
}

fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 3, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '%' => [5, 1, 2, 4, 5],
        '_' => [0, 0, 0, 0, 7],
        _ => [0; 5],
    }
}

impl Canvas {
    /// A white canvas.
    pub fn new(width: usize, height: usize) -> Self {
        Canvas {
            width,
            height,
            rgb: vec![255; width * height * 3],
        }
    }

    /// The colour at `(x, y)`, if inside.
    pub fn pixel(&self, x: usize, y: usize) -> Option<Rgb> {
        (x < self.width && y < self.height).then(|| {
            let i = 3 * (y * self.width + x);
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// Sets one pixel (ignored outside the canvas).
    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = 3 * (y as usize * self.width + x as usize);
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fills the rectangle `[x0, x1) x [y0, y1)` (clipped).
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb) {
        for y in y0.max(0)..y1.min(self.height as i64) {
            for x in x0.max(0)..x1.min(self.width as i64) {
                self.set(x, y, c);
            }
        }
    }

    /// Draws a line (Bresenham).
    pub fn line(&mut self, (mut x0, mut y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        loop {
            self.set(x0, y0, c);
            if x0 == x1 && y0 == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x0 += sx;
            }
            if e2 <= dx {
                err += dx;
                y0 += sy;
            }
        }
    }

    /// Draws text with its top-left corner at `(x, y)`, each font pixel `scale` pixels wide.
    pub fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: Rgb) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            let ox = x + k as i64 * 4 * scale;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        let px = ox + col * scale;
                        let py = y + row as i64 * scale;
                        self.fill_rect(px, py, px + scale, py + scale, c);
                    }
                }
            }
        }
    }

    /// Width in pixels of `s` drawn at `scale`.
    pub fn text_width(s: &str, scale: i64) -> i64 {
        (s.chars().count() as i64 * 4 - 1).max(0) * scale
    }

    /// Encodes the image as PNG bytes.
    ///
    /// # Errors
    /// [`PlotError::Png`] if encoding fails.
    pub fn encode_png(&self) -> Result<Vec<u8>, PlotError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            w.write_image_data(&self.rgb)?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG file.
    ///
    /// # Errors
    /// [`PlotError`] naming the file.
    pub fn save_png(&self, path: &Path) -> Result<(), PlotError> {
        let bytes = self.encode_png()?;
        let io = |source| PlotError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut f = std::fs::File::create(path).map_err(io)?;
        f.write_all(&bytes).map_err(io)
    }
}

/// A named series of values (one per category for bar charts, samples for histograms).
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// The values.
    pub values: Vec<f64>,
}

const W: usize = 720;
const H: usize = 420;
const LEFT: i64 = 70;
const RIGHT: i64 = 20;
const TOP: i64 = 40;
const BOTTOM: i64 = 60;

fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Frame, title, y axis with 5 ticks over `[0, ymax]`, legend; returns the plot area
/// `(x0, y0, x1, y1)` in pixels.
fn axes(
    c: &mut Canvas,
    title: &str,
    y_label: &str,
    ymax: f64,
    legend: &[&str],
) -> (i64, i64, i64, i64) {
    let (x0, y0, x1, y1) = (LEFT, TOP, W as i64 - RIGHT, H as i64 - BOTTOM);
    c.text(LEFT, 10, title, 3, BLACK);
    for k in 0..=5 {
        let v = ymax * f64::from(k) / 5.0;
        let y = y1 - ((y1 - y0) as f64 * f64::from(k) / 5.0) as i64;
        c.line((x0, y), (x1, y), GREY);
        let t = fmt_tick(v);
        c.text(x0 - 6 - Canvas::text_width(&t, 2), y - 5, &t, 2, BLACK);
    }
    c.text(4, y0 - 14, y_label, 2, BLACK);
    c.line((x0, y0), (x0, y1), BLACK);
    c.line((x0, y1), (x1, y1), BLACK);
    let mut lx = x1;
    for (i, l) in legend.iter().enumerate().rev() {
        lx -= Canvas::text_width(l, 2) + 24;
        c.fill_rect(lx, y0 + 4, lx + 10, y0 + 14, PALETTE[i % PALETTE.len()]);
        c.text(lx + 14, y0 + 4, l, 2, BLACK);
    }
    (x0, y0, x1, y1)
}

fn nice_max(m: f64) -> f64 {
    if !m.is_finite() || m <= 0.0 {
        return 1.0;
    }
    let p = 10f64.powf(m.log10().floor());
    for k in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if k * p >= m {
            return k * p;
        }
    }
    10.0 * p
}

/// A grouped bar chart: one group per category, one bar per series (in palette colours).
pub fn bar_chart(title: &str, y_label: &str, categories: &[&str], series: &[Series]) -> Canvas {
    let mut c = Canvas::new(W, H);
    let ymax = nice_max(
        series
            .iter()
            .flat_map(|s| s.values.iter().copied())
            .fold(0.0, f64::max),
    );
    let legend: Vec<&str> = series.iter().map(|s| s.label.as_str()).collect();
    let (x0, y0, x1, y1) = axes(
        &mut c,
        title,
        y_label,
        ymax,
        if series.len() > 1 { &legend } else { &[] },
    );
    let ng = categories.len().max(1) as i64;
    let gw = (x1 - x0) / ng;
    let ns = series.len().max(1) as i64;
    let bw = (gw * 7 / 10 / ns).max(1);
    for (g, cat) in categories.iter().enumerate() {
        let gx = x0 + g as i64 * gw + (gw - bw * ns) / 2;
        for (si, s) in series.iter().enumerate() {
            let v = s.values.get(g).copied().unwrap_or(0.0).max(0.0);
            let h = ((y1 - y0) as f64 * v / ymax).round() as i64;
            let bx = gx + si as i64 * bw;
            c.fill_rect(bx, y1 - h, bx + bw - 1, y1, PALETTE[si % PALETTE.len()]);
            let t = fmt_tick(v);
            c.text(
                bx + (bw - Canvas::text_width(&t, 1)) / 2,
                y1 - h - 7,
                &t,
                1,
                BLACK,
            );
        }
        let tw = Canvas::text_width(cat, 2);
        c.text(x0 + g as i64 * gw + (gw - tw) / 2, y1 + 8, cat, 2, BLACK);
    }
    c
}

/// Histograms of several series over `bins` equal bins of `[lo, hi]` (values outside are
/// clamped into the end bins), drawn as step lines of the fraction of each series per bin.
pub fn histogram(
    title: &str,
    x_label: &str,
    series: &[Series],
    bins: usize,
    lo: f64,
    hi: f64,
) -> Canvas {
    let bins = bins.max(1);
    let hists: Vec<Vec<f64>> = series
        .iter()
        .map(|s| {
            let mut h = vec![0.0; bins];
            let n = s.values.iter().filter(|v| v.is_finite()).count().max(1) as f64;
            for &v in s.values.iter().filter(|v| v.is_finite()) {
                let b = (((v - lo) / (hi - lo)) * bins as f64).floor();
                let b = b.clamp(0.0, (bins - 1) as f64) as usize;
                h[b] += 1.0 / n;
            }
            h
        })
        .collect();
    let ymax = nice_max(hists.iter().flatten().copied().fold(0.0, f64::max));
    let mut c = Canvas::new(W, H);
    let legend: Vec<&str> = series.iter().map(|s| s.label.as_str()).collect();
    let (x0, y0, x1, y1) = axes(&mut c, title, "FRACTION", ymax, &legend);
    let bw = (x1 - x0) as f64 / bins as f64;
    for (si, h) in hists.iter().enumerate() {
        let col = PALETTE[si % PALETTE.len()];
        let mut prev = y1;
        for (b, &v) in h.iter().enumerate() {
            let xa = x0 + (b as f64 * bw) as i64;
            let xb = x0 + ((b + 1) as f64 * bw) as i64;
            let y = y1 - ((y1 - y0) as f64 * v / ymax).round() as i64;
            c.line((xa, prev), (xa, y), col);
            c.line((xa, y), (xb, y), col);
            c.line((xa, y + 1), (xb, y + 1), col);
            prev = y;
        }
        c.line((x1, prev), (x1, y1), col);
    }
    for k in 0..=4 {
        let v = lo + (hi - lo) * f64::from(k) / 4.0;
        let x = x0 + ((x1 - x0) as f64 * f64::from(k) / 4.0) as i64;
        c.line((x, y1), (x, y1 + 4), BLACK);
        let t = fmt_tick(v);
        c.text(x - Canvas::text_width(&t, 2) / 2, y1 + 8, &t, 2, BLACK);
    }
    c.text(
        x0 + (x1 - x0 - Canvas::text_width(x_label, 2)) / 2,
        y1 + 30,
        x_label,
        2,
        BLACK,
    );
    let _ = WHITE;
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trips_through_the_decoder() {
        let mut c = Canvas::new(17, 9);
        c.set(3, 4, [1, 2, 3]);
        let bytes = c.encode_png().expect("encodes");
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().expect("header");
        let mut buf = vec![0; r.output_buffer_size().expect("size")];
        let info = r.next_frame(&mut buf).expect("frame");
        assert_eq!((info.width, info.height), (17, 9));
        assert_eq!(&buf[3 * (4 * 17 + 3)..3 * (4 * 17 + 3) + 3], &[1, 2, 3]);
    }

    #[test]
    fn bar_heights_are_proportional_to_values() {
        let s = Series {
            label: "A".into(),
            values: vec![1.0, 2.0],
        };
        let c = bar_chart("T", "Y", &["X", "Y"], &[s]);
        // Count bar-coloured pixels in each group's column band.
        let col = PALETTE[0];
        let count = |x0: usize, x1: usize| {
            (x0..x1)
                .flat_map(|x| (0..c.height).map(move |y| (x, y)))
                .filter(|&(x, y)| c.pixel(x, y) == Some(col))
                .count() as f64
        };
        let mid = LEFT as usize + (W - LEFT as usize - RIGHT as usize) / 2;
        let (a, b) = (count(LEFT as usize, mid), count(mid, W));
        assert!(a > 0.0 && (b / a - 2.0).abs() < 0.05, "{a} {b}");
    }

    #[test]
    fn histogram_and_text_draw_something() {
        let s = Series {
            label: "LOCO".into(),
            values: vec![0.1, 0.2, 0.2, 0.9],
        };
        let c = histogram("H", "M", &[s], 10, 0.0, 1.0);
        assert!(c.rgb.chunks(3).any(|p| p == PALETTE[0]));
        let mut t = Canvas::new(20, 8);
        t.text(0, 0, "A1", 1, BLACK);
        assert!(t.rgb.chunks(3).any(|p| p == BLACK));
        assert_eq!(Canvas::text_width("AB", 2), 14);
    }
}
