//! What makes a picture read on its own: the scene's name and the time at the top, a scale bar
//! at the bottom, and a legend of what the colours are down the right side. The renderer draws
//! only triangles, so the text is set in a small built-in block font (5 × 7 cells, capitals,
//! digits and the punctuation the captions use), each lit cell a square of pixels.

use super::frame::{
    Frame, Rgba, CHAIN_COLOUR, CONTACT_ARROW_M_PER_N, CONTACT_COLOUR, ELLIPSE_COLOUR,
    ELLIPSE_M_PER_DECADE, OBJECT_COLOUR, POINT_COLOUR, SPRING_COLOUR,
};

/// A picture's caption.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Caption {
    /// The scene's name.
    pub title: String,
    /// The time of the picture, s.
    pub time_s: Option<f64>,
}

/// An axis-aligned rectangle in pixels (x right, y down): corner, size, colour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelRect {
    /// Left edge, px.
    pub x: f64,
    /// Top edge, px.
    pub y: f64,
    /// Width, px.
    pub w: f64,
    /// Height, px.
    pub h: f64,
    /// Colour.
    pub colour: Rgba,
}

/// Size of one font cell, px.
const CELL: f64 = 2.0;
/// A glyph's advance: 5 cells and one of space.
const ADVANCE: f64 = 6.0 * CELL;
/// A line's height: 7 cells and 4 of space.
const LINE: f64 = 11.0 * CELL;
/// Margin from the picture's edges, px.
const MARGIN: f64 = 10.0;
/// Width kept free for the legend on the right, px.
pub const LEGEND_WIDTH: f64 = 250.0;
/// Height kept free for the title above the drawing and the scale bar below it, px.
pub const BAND_HEIGHT: f64 = 40.0;
const TEXT_COLOUR: Rgba = [30, 30, 30, 255];

/// A glyph's rows, top first, the leftmost cell in bit 4.
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1E, 0x01, 0x01, 0x0E, 0x01, 0x01, 0x1E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0x01, 0x02, 0x02, 0x04, 0x08, 0x08, 0x10],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        // Anything else: a question mark.
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0, 0x04],
    }
}

/// `text` (set in capitals) with its top-left corner at (x, y), px.
pub fn text(text: &str, x: f64, y: f64, colour: Rgba) -> Vec<PixelRect> {
    let mut out = Vec::new();
    for (i, c) in text.chars().flat_map(char::to_uppercase).enumerate() {
        let left = x + i as f64 * ADVANCE;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) != 0 {
                    out.push(PixelRect {
                        x: left + col as f64 * CELL,
                        y: y + row as f64 * CELL,
                        w: CELL,
                        h: CELL,
                        colour,
                    });
                }
            }
        }
    }
    out
}

/// The legend's entries: what each colour of the frame stands for, for the colours it uses.
fn legend(frame: &Frame) -> Vec<(Rgba, &'static str)> {
    let used = |c: Rgba| {
        frame.lines.iter().any(|l| l.colour == c) || frame.discs.iter().any(|d| d.colour == c)
    };
    [
        (CHAIN_COLOUR, "actuator chains"),
        (SPRING_COLOUR, "spring part"),
        (POINT_COLOUR, "control points"),
        (ELLIPSE_COLOUR, "stiffness ellipses"),
        (CONTACT_COLOUR, "contact forces"),
        (OBJECT_COLOUR, "object"),
    ]
    .into_iter()
    .filter(|&(c, _)| used(c))
    .collect()
}

/// The longest length of 1, 2 or 5 × 10ᵏ m at most `longest` m.
fn round_length(longest: f64) -> f64 {
    let decade = 10f64.powf(longest.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * decade)
        .find(|&l| l <= longest)
        .unwrap_or(decade)
}

/// A length for the scale bar's label: millimetres below a metre.
fn length_label(metres: f64) -> String {
    if metres < 1.0 {
        format!("{} mm", (metres * 1e3).round())
    } else {
        format!("{} m", metres)
    }
}

/// The caption's rectangles for a `width` × `height` picture at `scale` pixels per metre.
pub fn overlay(
    caption: &Caption,
    frame: &Frame,
    scale: f64,
    width: u32,
    height: u32,
) -> Vec<PixelRect> {
    let (w, h) = (width as f64, height as f64);
    let mut out = Vec::new();
    // Title and time, top left.
    let mut title = caption.title.clone();
    if let Some(t) = caption.time_s {
        title.push_str(&format!("   t = {t:.3} s"));
    }
    out.extend(text(&title, MARGIN, MARGIN, TEXT_COLOUR));
    // Scale bar, bottom left: a round length of at most a quarter of the drawing's width.
    if scale.is_finite() && scale > 0.0 {
        let length = round_length(0.25 * (w - LEGEND_WIDTH) / scale);
        let bar = length * scale;
        let y = h - MARGIN - 7.0 * CELL;
        out.push(PixelRect {
            x: MARGIN,
            y: y + 2.0 * CELL,
            w: bar,
            h: 3.0 * CELL,
            colour: TEXT_COLOUR,
        });
        for x in [MARGIN, MARGIN + bar - CELL] {
            out.push(PixelRect {
                x,
                y,
                w: CELL,
                h: 7.0 * CELL,
                colour: TEXT_COLOUR,
            });
        }
        out.extend(text(
            &length_label(length),
            MARGIN + bar + ADVANCE,
            y,
            TEXT_COLOUR,
        ));
    }
    // Legend, right: a swatch and a name per colour used.
    let x = w - LEGEND_WIDTH + MARGIN;
    let mut y = BAND_HEIGHT;
    for (colour, name) in legend(frame) {
        out.push(PixelRect {
            x,
            y,
            w: 4.0 * CELL,
            h: 7.0 * CELL,
            colour,
        });
        out.extend(text(name, x + 6.0 * CELL, y, TEXT_COLOUR));
        y += LINE;
        // The arrows' and the ellipses' scales.
        let note = match colour {
            CONTACT_COLOUR => Some(format!(
                "{} mm per N",
                (CONTACT_ARROW_M_PER_N * 1e3).round()
            )),
            ELLIPSE_COLOUR => Some(format!(
                "{} mm per decade N/m",
                (ELLIPSE_M_PER_DECADE * 1e3).round()
            )),
            _ => None,
        };
        if let Some(note) = note {
            out.extend(text(&note, x + 6.0 * CELL, y, TEXT_COLOUR));
            y += LINE;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_bars_are_round_lengths() {
        assert_eq!(round_length(0.073), 0.05);
        assert_eq!(round_length(0.031), 0.02);
        assert_eq!(round_length(0.0199), 0.01);
        assert_eq!(length_label(0.05), "50 mm");
    }
}
