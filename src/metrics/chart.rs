//! The benchmark's PNG bar chart, drawn with the `image` crate and a 3×5 pixel font of its own (no font files):
//! one panel per metric, one horizontal bar per method.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::benchmark::MethodReport;

/// The chart could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
#[error("cannot write the chart {}: {source}", path.display())]
pub struct ChartError {
    /// The PNG file.
    pub path: PathBuf,
    /// The encoder's or the file system's error.
    #[source]
    pub source: image::ImageError,
}

/// 3×5 glyphs, one row of three bits per line, top first.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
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
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [6, 1, 2, 4, 7],
        '3' => [6, 1, 2, 1, 6],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 6, 1, 6],
        '6' => [3, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 6],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '/' => [1, 1, 2, 4, 4],
        '_' => [0, 0, 0, 0, 7],
        ':' => [0, 2, 0, 2, 0],
        _ => [0, 0, 0, 0, 0],
    }
}

const SCALE: u32 = 2;
const CHAR_W: u32 = 4 * SCALE;

fn text(image: &mut RgbImage, x: u32, y: u32, content: &str, color: Rgb<u8>) {
    for (i, c) in content.chars().enumerate() {
        let rows = glyph(c);
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3u32 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..SCALE {
                        for dx in 0..SCALE {
                            let px = x + i as u32 * CHAR_W + col * SCALE + dx;
                            let py = y + r as u32 * SCALE + dy;
                            if px < image.width() && py < image.height() {
                                image.put_pixel(px, py, color);
                            }
                        }
                    }
                }
            }
        }
    }
}

fn fill(image: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, color: Rgb<u8>) {
    for py in y..(y + h).min(image.height()) {
        for px in x..(x + w).min(image.width()) {
            image.put_pixel(px, py, color);
        }
    }
}

/// One panel of the chart: its label and the value it shows of a method.
type Panel = (&'static str, fn(&MethodReport) -> f64);

const PALETTE: [Rgb<u8>; 8] = [
    Rgb([90, 90, 90]),
    Rgb([214, 39, 40]),
    Rgb([31, 119, 180]),
    Rgb([44, 160, 44]),
    Rgb([148, 103, 189]),
    Rgb([255, 127, 14]),
    Rgb([140, 86, 75]),
    Rgb([23, 190, 207]),
];

/// Draws one panel per metric (MPJPE, PA-MPJPE, RR-MPJPE, accel error, BoneMAE, BoneStdDev) with one bar per
/// method under `title`, and writes it as a PNG to `path`.
pub fn draw(methods: &[MethodReport], title: &str, path: &Path) -> Result<(), ChartError> {
    let panels: [Panel; 6] = [
        ("MPJPE (mm)", |m| m.mpjpe_mm),
        ("PA-MPJPE (mm)", |m| m.pa_mpjpe_mm),
        ("RR-MPJPE (mm)", |m| m.rr_mpjpe_mm),
        ("accel error (mm/frame2)", |m| m.accel_error_mm),
        ("BoneMAE (mm)", |m| m.bone_mae_mm),
        ("BoneStdDev (mm)", |m| m.bone_std_mm),
    ];
    let label_w = 12 * CHAR_W;
    let bar_w = 260;
    let row_h = 16;
    let panel_w = label_w + bar_w + 9 * CHAR_W + 20;
    let panel_h = 30 + row_h * methods.len() as u32 + 10;
    let columns = 2;
    let rows = panels.len().div_ceil(columns) as u32;
    let width = panel_w * columns as u32 + 20;
    let height = 40 + panel_h * rows + 10;
    let mut image = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let ink = Rgb([20, 20, 20]);
    text(&mut image, 10, 12, title, ink);
    for (p, (label, value)) in panels.iter().enumerate() {
        let x0 = 10 + (p % columns) as u32 * panel_w;
        let y0 = 40 + (p / columns) as u32 * panel_h;
        text(&mut image, x0, y0 + 6, label, ink);
        let values: Vec<f64> = methods.iter().map(value).collect();
        // Scale to 1.5 × the noisy input where there is one, so that one diverging method does not squash
        // the rest; longer bars are cut at the edge and their printed value keeps the truth.
        let largest = values
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let noisy_cap = methods
            .iter()
            .zip(&values)
            .find(|(m, _)| m.name == "noisy")
            .map(|(_, v)| 1.5 * v);
        let top = noisy_cap.map_or(largest, |cap| largest.min(cap)).max(1e-12);
        for (k, (method, v)) in methods.iter().zip(&values).enumerate() {
            let y = y0 + 26 + k as u32 * row_h;
            text(&mut image, x0, y + 2, &method.name, ink);
            let length = if v.is_finite() {
                (v.min(top) / top * bar_w as f64).round() as u32
            } else {
                0
            };
            fill(
                &mut image,
                x0 + label_w,
                y,
                length.max(1),
                row_h - 4,
                PALETTE[k % PALETTE.len()],
            );
            text(
                &mut image,
                x0 + label_w + length + 4,
                y + 2,
                &format!("{v:.1}"),
                ink,
            );
        }
    }
    image.save(path).map_err(|source| ChartError {
        path: path.to_path_buf(),
        source,
    })
}
