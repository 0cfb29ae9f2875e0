//! Pictures of the road from above (like the paper's Figure 5): a raster [`Frame`]
//! written as PNG or as an animated GIF, and a [`text`] frame for terminals.

use std::io::Write;

use crate::{Highway, HighwayConfig, HighwayError, Lane, Result};

/// The colours of a [`Frame`], RGB; a pixel holds an index into this table.
pub const PALETTE: [[u8; 3]; 9] = [
    [0x4c, 0x8c, 0x3c], // 0 grass
    [0xb9, 0xa8, 0x86], // 1 shoulder (drivable gravel)
    [0x55, 0x58, 0x5c], // 2 asphalt
    [0xf2, 0xf2, 0xf2], // 3 lane markings
    [0xd6, 0x27, 0x28], // 4 our car
    [0x1f, 0x77, 0xb4], // 5 other cars
    [0xff, 0xb0, 0x00], // 6 our car in a collision
    [0x20, 0x22, 0x26], // 7 windscreens
    [0x9a, 0xc6, 0xe8], // 8 the edge of the view (where cars appear)
];

const GRASS: u8 = 0;
const SHOULDER: u8 = 1;
const ASPHALT: u8 = 2;
const MARKING: u8 = 3;
const OURS: u8 = 4;
const THEIRS: u8 = 5;
const CRASH: u8 = 6;
const GLASS: u8 = 7;
const HORIZON: u8 = 8;

/// A picture: `width x height` indices into [`PALETTE`], row-major, top row first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Palette indices.
    pub pixels: Vec<u8>,
}

/// Grass each side of the shoulders, metres.
const MARGIN: f64 = 1.5;
/// Road seen beyond the spawn line and behind the last seen car, metres.
const BEYOND: f64 = 3.0;
/// Lane marking dashes and their period along the road, metres.
const DASH: (f64, f64) = (3.0, 12.0);

impl Frame {
    /// The road around our car now, `scale` pixels per metre (top: ahead).
    ///
    /// # Panics
    /// If `scale` is not a finite positive number, or so small that the picture would
    /// have no pixel.
    pub fn draw(sim: &Highway, scale: f64) -> Frame {
        assert!(scale.is_finite() && scale > 0.0, "a frame's scale must be a finite positive number, got {scale}");
        let c = sim.config();
        let lane_w = c.lane_width;
        let step = c.step_length();
        let top = sim.config().spawn_offset() as f64 * step - c.car_length / 2.0 - BEYOND;
        let bottom = sim.config().last_offset() as f64 * step + c.car_length / 2.0 + BEYOND;
        let width_m = 2.0 * MARGIN + 5.0 * lane_w;
        let width = (width_m * scale).round() as usize;
        let height = ((bottom - top) * scale).round() as usize;
        assert!(width > 0 && height > 0, "scale {scale} draws a frame of {width} x {height} pixels");
        let mut pixels = vec![GRASS; width * height];
        let travelled = sim.tick() as f64 * c.speed / c.hz;
        let line = (0.15 * scale).max(1.0);
        // The front of a car that has just appeared: the edge of what can be seen.
        let horizon_row = ((c.spawn_offset() as f64 * step - c.car_length / 2.0 - top) * scale).round() as usize;
        for y in 0..height {
            let along = top + (y as f64 + 0.5) / scale;
            // Road coordinate under this row: we are at `travelled`, `along` behind us.
            let ground = (travelled - along).rem_euclid(DASH.1);
            let horizon = y == horizon_row;
            for x in 0..width {
                let across = (x as f64 + 0.5) / scale - MARGIN;
                let band = (across / lane_w).floor();
                let pixel = &mut pixels[y * width + x];
                if !(0.0..5.0).contains(&band) {
                    continue;
                }
                let on_line = |b: f64| (across - lane_w * b).abs() * scale < line / 2.0 + 0.5;
                *pixel = if band as usize == 0 || band as usize == 4 { SHOULDER } else { ASPHALT };
                if on_line(1.0) || on_line(4.0) || ((on_line(2.0) || on_line(3.0)) && ground < DASH.0) {
                    *pixel = MARKING;
                }
                if horizon && (1.0..4.0).contains(&band) {
                    *pixel = HORIZON;
                }
            }
        }
        let mut car = |centre_x: f64, centre_along: f64, body: u8| {
            let (half_l, half_w) = (0.45 * c.car_length, 0.27 * lane_w);
            let y0 = ((centre_along - half_l - top) * scale).round().max(0.0) as usize;
            let y1 = (((centre_along + half_l - top) * scale).round() as usize).min(height);
            let x0 = ((centre_x + MARGIN - half_w) * scale).round().max(0.0) as usize;
            let x1 = (((centre_x + MARGIN + half_w) * scale).round() as usize).min(width);
            for y in y0..y1 {
                let from_front = (y - y0) as f64 / scale;
                let glass = (0.22 * c.car_length..0.38 * c.car_length).contains(&from_front);
                for x in x0..x1 {
                    let inner = x > x0 && x + 1 < x1;
                    pixels[y * width + x] = if glass && inner { GLASS } else { body };
                }
            }
        };
        for other in sim.cars() {
            let centre = (other.lane.index() as f64 + 0.5) * lane_w;
            car(centre, other.offset as f64 * step, THEIRS);
        }
        let ours = (sim.lateral() as f64 / c.lane_change_ticks as f64 + 0.5) * lane_w;
        car(ours, 0.0, if sim.collision() { CRASH } else { OURS });
        Frame { width, height, pixels }
    }

    /// Frames side by side with `gap` pixels of grass between them (same heights).
    pub fn side_by_side(frames: &[Frame], gap: usize) -> Frame {
        let height = frames.iter().map(|f| f.height).max().unwrap_or(0);
        let width = frames.iter().map(|f| f.width).sum::<usize>() + gap * frames.len().saturating_sub(1);
        let mut pixels = vec![GRASS; width * height];
        let mut left = 0;
        for f in frames {
            for y in 0..f.height {
                pixels[y * width + left..y * width + left + f.width]
                    .copy_from_slice(&f.pixels[y * f.width..(y + 1) * f.width]);
            }
            left += f.width + gap;
        }
        Frame { width, height, pixels }
    }

    /// Writes the frame as an indexed-colour PNG.
    pub fn write_png<W: Write>(&self, out: W) -> Result<()> {
        let mut encoder = png::Encoder::new(out, self.width as u32, self.height as u32);
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_palette(PALETTE.concat());
        let mut writer = encoder.write_header().map_err(|e| HighwayError::Image(e.to_string()))?;
        writer.write_image_data(&self.pixels).map_err(|e| HighwayError::Image(e.to_string()))?;
        writer.finish().map_err(|e| HighwayError::Image(e.to_string()))
    }
}

/// Writes `frames` (all of one size) as an animated GIF that loops, `delay_cs`
/// hundredths of a second per frame (10 plays a drive in real time at 10 Hz). Each
/// frame after the first stores only the pixels that changed (the others are
/// transparent over the previous frame), which makes a drive about ten times smaller.
pub fn write_gif<W: Write>(out: W, frames: &[Frame], delay_cs: u16) -> Result<()> {
    let first = frames.first().ok_or_else(|| HighwayError::Image("an animation needs a frame".into()))?;
    let size = |n: usize| u16::try_from(n).map_err(|_| HighwayError::Image(format!("{n} pixels is too large")));
    let (w, h) = (size(first.width)?, size(first.height)?);
    if w == 0 || h == 0 {
        return Err(HighwayError::Image(format!("a frame of {w} x {h} pixels has nothing to show")));
    }
    let e = |e: gif::EncodingError| HighwayError::Image(e.to_string());
    let mut palette = PALETTE.concat();
    palette.extend([0, 0, 0]);
    let unchanged = PALETTE.len() as u8;
    let mut encoder = gif::Encoder::new(out, w, h, &palette).map_err(e)?;
    encoder.set_repeat(gif::Repeat::Infinite).map_err(e)?;
    let mut previous: Option<&Frame> = None;
    for frame in frames {
        if (frame.width, frame.height) != (first.width, first.height) {
            return Err(HighwayError::Image("the frames of an animation differ in size".into()));
        }
        let pixels = match previous {
            None => frame.pixels.clone(),
            Some(p) => frame
                .pixels
                .iter()
                .zip(&p.pixels)
                .map(|(&now, &then)| if now == then { unchanged } else { now })
                .collect(),
        };
        let mut f = gif::Frame::from_indexed_pixels(w, h, pixels, previous.map(|_| unchanged));
        f.delay = delay_cs;
        f.dispose = gif::DisposalMethod::Keep;
        encoder.write_frame(&f).map_err(e)?;
        previous = Some(frame);
    }
    Ok(())
}

/// Characters of the [`text`] picture: shoulders, lane lines, cars.
pub mod glyph {
    /// A shoulder.
    pub const SHOULDER: char = '.';
    /// The road's edge.
    pub const EDGE: char = '|';
    /// A dash of the line between two lanes.
    pub const DASH: char = ':';
    /// Another car.
    pub const CAR: char = '#';
    /// Our car.
    pub const OURS: char = '@';
    /// Our car while it collides.
    pub const CRASH: char = 'X';
}

/// The road around our car as lines of ASCII, ahead at the top, for a terminal: two
/// lines per car length (2.5 m each), each lane `2 * lane_change_ticks` characters
/// wide so that every sideways position is a column. See [`glyph`].
pub fn text(sim: &Highway) -> Vec<String> {
    let c = sim.config();
    let m = c.lane_change_ticks;
    let band = 2 * m;
    let row_m = c.car_length / 2.0;
    let step = c.step_length();
    let top = sim.config().spawn_offset() as f64 * step - c.car_length / 2.0;
    let bottom = sim.config().last_offset() as f64 * step + c.car_length / 2.0;
    let rows = ((bottom - top) / row_m).ceil() as usize;
    let travelled = sim.tick() as f64 * c.speed / c.hz;
    let width = 5 * band;
    let mut grid: Vec<Vec<char>> = (0..rows)
        .map(|r| {
            let along = top + (r as f64 + 0.5) * row_m;
            let dashed = (travelled - along).rem_euclid(2.0 * row_m * 2.0) < 2.0 * row_m;
            (0..width)
                .map(|x| match (x / band, x % band) {
                    (1 | 4, 0) => glyph::EDGE,
                    (2 | 3, 0) if dashed => glyph::DASH,
                    (0 | 4, _) => glyph::SHOULDER,
                    _ => ' ',
                })
                .collect()
        })
        .collect();
    let mut put = |centre_col: usize, along: f64, ch: char| {
        for (r, row) in grid.iter_mut().enumerate() {
            let y = top + (r as f64 + 0.5) * row_m;
            if (along - c.car_length / 2.0..along + c.car_length / 2.0).contains(&y) {
                let cols = centre_col.saturating_sub(2)..(centre_col + 2).min(width);
                row[cols].iter_mut().for_each(|x| *x = ch);
            }
        }
    };
    for other in sim.cars() {
        put(other.lane.index() * band + band / 2, other.offset as f64 * step, glyph::CAR);
    }
    let ours = sim.lateral() * 2 + m;
    put(ours, 0.0, if sim.collision() { glyph::CRASH } else { glyph::OURS });
    grid.into_iter().map(|r| r.into_iter().collect()).collect()
}

/// A one-line status for [`text`]: time, lane, distance to the closest car in our
/// lane (negative ahead).
pub fn status(sim: &Highway) -> String {
    let d = sim.distance().map_or_else(|| "none seen".to_owned(), distance_text);
    let lane = sim.lane().feature_name();
    format!("t = {:5.1} s  {lane:<13} closest car in lane: {d}", sim.tick() as f64 / sim.config().hz)
}

fn distance_text(d: i64) -> String {
    format!("{d:+} car lengths")
}

/// The widest [`status`] line of a drive of `ticks` ticks: the longest time, lane name
/// and distance it can show (a terminal narrower than that cuts the line).
pub fn status_width(config: &HighwayConfig, ticks: usize) -> usize {
    let time = format!("{:5.1}", ticks as f64 / config.hz).len();
    let lane = Lane::ALL.iter().map(|l| l.feature_name().len()).max().unwrap_or(0).max(13);
    let distances = -(config.view_ahead as i64)..=config.view_behind as i64;
    let d = distances.map(|d| distance_text(d).len()).chain(["none seen".len()]).max().unwrap_or(0);
    "t = ".len() + time + " s  ".len() + lane + " closest car in lane: ".len() + d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_lines_fit_their_width() {
        let config = HighwayConfig::default();
        let ticks = 12_000;
        let width = status_width(&config, ticks);
        let mut sim = Highway::new(&config, 5).unwrap();
        let mut widest = 0;
        for t in 0..ticks {
            widest = widest.max(status(&sim).len());
            sim.step(Lane::ALL[(t / 37) % Lane::ALL.len()]);
        }
        assert!(widest <= width, "{widest} > {width}");
        // At 1200 s the time has one digit more than the default drive's.
        assert_eq!(status_width(&config, ticks), status_width(&config, 1200) + 1);
    }

    #[test]
    fn pictures_show_the_cars_where_they_are() {
        let config = HighwayConfig { spawn_probability: 0.0, ..HighwayConfig::default() };
        let mut sim = Highway::new(&config, 0).unwrap();
        while !sim.cars().is_empty() {
            sim.step(Lane::Middle);
        }
        let lines = text(&sim);
        assert_eq!(lines.len(), 22);
        assert!(lines.iter().all(|l| l.len() == 30));
        let ours: Vec<usize> = lines.iter().enumerate().filter(|(_, l)| l.contains('@')).map(|(i, _)| i).collect();
        assert_eq!(ours, [15, 16], "{lines:#?}");
        assert_eq!(lines[15].find('@'), Some(13));
        let frame = Frame::draw(&sim, 4.0);
        assert_eq!(frame.pixels.len(), frame.width * frame.height);
        let count = |i: u8| frame.pixels.iter().filter(|&&p| p == i).count();
        assert!(count(OURS) > 0 && count(THEIRS) == 0 && count(CRASH) == 0);
        let mut png = Vec::new();
        frame.write_png(&mut png).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // Nothing to show is refused, as write_png refuses it.
        let empty = Frame { width: 0, height: 0, pixels: Vec::new() };
        let err = write_gif(Vec::new(), &[empty], 10).unwrap_err().to_string();
        assert!(err.contains("0 x 0 pixels"), "{err}");
        for scale in [0.0, -1.0, f64::NAN, 1e-9] {
            assert!(std::panic::catch_unwind(|| Frame::draw(&sim, scale)).is_err(), "scale {scale}");
        }
    }

    #[test]
    fn animations_decode_to_the_frames_drawn() {
        let config = HighwayConfig::default();
        let mut sim = Highway::new(&config, 5).unwrap();
        let mut frames = Vec::new();
        for _ in 0..20 {
            frames.push(Frame::draw(&sim, 3.0));
            sim.step(Lane::OffroadLeft);
        }
        let mut bytes = Vec::new();
        write_gif(&mut bytes, &frames, 10).unwrap();
        assert_eq!(&bytes[..6], b"GIF89a");
        let mut options = gif::DecodeOptions::new();
        options.set_color_output(gif::ColorOutput::Indexed);
        let mut decoder = options.read_info(&bytes[..]).unwrap();
        let mut canvas: Vec<u8> = Vec::new();
        let mut decoded = 0;
        while let Some(f) = decoder.read_next_frame().unwrap() {
            assert_eq!((f.width as usize, f.height as usize, f.delay), (frames[0].width, frames[0].height, 10));
            if canvas.is_empty() {
                canvas = f.buffer.to_vec();
            } else {
                for (c, &p) in canvas.iter_mut().zip(f.buffer.iter()) {
                    if Some(p) != f.transparent {
                        *c = p;
                    }
                }
            }
            assert_eq!(canvas, frames[decoded].pixels, "frame {decoded}");
            decoded += 1;
        }
        assert_eq!(decoded, 20);
    }
}
