//! Target shapes as users draw them: ASCII grids and PNG images, read into a
//! binary grid with y pointing up.

use std::fmt;

/// Largest PNG a shape may come from, pixels.
pub const MAX_PIXELS: u64 = 16_000_000;

/// A binary grid: `black[y * width + x]`, row `y = 0` at the bottom.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BinaryGrid {
    pub width: usize,
    pub height: usize,
    pub black: Vec<bool>,
}

/// Why a shape could not be read. Line and column are 1-based and point into
/// the ASCII file; PNG errors have none.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShapeError {
    pub line: Option<usize>,
    pub column: Option<usize>,
    pub message: String,
}

impl fmt::Display for ShapeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, self.column) {
            (Some(l), Some(c)) => write!(f, "{l}:{c}: {}", self.message),
            (Some(l), None) => write!(f, "{l}: {}", self.message),
            _ => write!(f, "{}", self.message),
        }
    }
}

fn err(line: Option<usize>, column: Option<usize>, message: impl Into<String>) -> ShapeError {
    ShapeError { line, column, message: message.into() }
}

impl BinaryGrid {
    pub fn get(&self, x: usize, y: usize) -> bool {
        self.black[y * self.width + x]
    }

    pub fn black_count(&self) -> usize {
        self.black.iter().filter(|b| **b).count()
    }

    /// Parses an ASCII grid: `#` black, `.` white, one row per line from top to
    /// bottom; lines starting with `;` are comments and blank lines are skipped.
    pub fn parse_ascii(text: &str) -> Result<BinaryGrid, ShapeError> {
        let mut rows: Vec<Vec<bool>> = Vec::new();
        let mut width_line = 0;
        for (ln, line) in text.lines().enumerate() {
            let line = line.trim_end_matches('\r');
            if line.trim().is_empty() || line.starts_with(';') {
                continue;
            }
            let mut row = Vec::with_capacity(line.len());
            for (col, ch) in line.chars().enumerate() {
                match ch {
                    '#' => row.push(true),
                    '.' => row.push(false),
                    other => {
                        return Err(err(
                            Some(ln + 1),
                            Some(col + 1),
                            format!("unexpected {other:?} in shape: use '#' for a black cell and '.' for a white one"),
                        ));
                    }
                }
            }
            if let Some(first) = rows.first()
                && first.len() != row.len()
            {
                return Err(err(
                    Some(ln + 1),
                    Some(row.len().min(first.len()) + 1),
                    format!(
                        "row has {} cells but the first row (line {width_line}) has {}: every row must be equally wide",
                        row.len(),
                        first.len()
                    ),
                ));
            }
            if rows.is_empty() {
                width_line = ln + 1;
            }
            rows.push(row);
        }
        if rows.is_empty() {
            return Err(err(None, None, "the shape has no rows: draw it with '#' (black) and '.' (white)"));
        }
        let (width, height) = (rows[0].len(), rows.len());
        let mut black = vec![false; width * height];
        for (r, row) in rows.iter().enumerate() {
            let y = height - 1 - r;
            black[y * width..(y + 1) * width].copy_from_slice(row);
        }
        Self::checked(BinaryGrid { width, height, black })
    }

    /// Decodes a PNG: each `cell_px`×`cell_px` block of pixels is one cell,
    /// black when more than half of its pixels are dark (luminance below half,
    /// transparency composited over white).
    pub fn parse_png(bytes: &[u8], cell_px: usize) -> Result<BinaryGrid, ShapeError> {
        if cell_px == 0 {
            return Err(err(None, None, "png_cell_px must be at least 1"));
        }
        let mut decoder = png::Decoder::new(bytes);
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = decoder.read_info().map_err(|e| err(None, None, format!("not a readable PNG: {e}")))?;
        let (w0, h0) = (reader.info().width as u64, reader.info().height as u64);
        if w0 * h0 > MAX_PIXELS {
            return Err(err(None, None, format!("image is {w0}x{h0} pixels; shapes are at most {MAX_PIXELS} pixels")));
        }
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).map_err(|e| err(None, None, format!("not a readable PNG: {e}")))?;
        let (w, h) = (info.width as usize, info.height as usize);
        let channels = info.color_type.samples();
        let dark = |x: usize, y: usize| -> bool {
            let px = &buf[y * info.line_size + x * channels..][..channels];
            let (lum, alpha) = match channels {
                1 => (px[0] as f64, 255.0),
                2 => (px[0] as f64, px[1] as f64),
                3 => (0.299 * px[0] as f64 + 0.587 * px[1] as f64 + 0.114 * px[2] as f64, 255.0),
                _ => (0.299 * px[0] as f64 + 0.587 * px[1] as f64 + 0.114 * px[2] as f64, px[3] as f64),
            };
            let a = alpha / 255.0;
            lum * a + 255.0 * (1.0 - a) < 128.0
        };
        let (width, height) = (w / cell_px, h / cell_px);
        if width == 0 || height == 0 {
            return Err(err(None, None, format!("image is {w}x{h} pixels, smaller than one {cell_px}-pixel cell")));
        }
        let mut black = vec![false; width * height];
        for cy in 0..height {
            for cx in 0..width {
                let mut n = 0;
                for py in cy * cell_px..(cy + 1) * cell_px {
                    for px in cx * cell_px..(cx + 1) * cell_px {
                        n += dark(px, py) as usize;
                    }
                }
                // Image rows go top to bottom; the grid's y goes up.
                black[(height - 1 - cy) * width + cx] = 2 * n > cell_px * cell_px;
            }
        }
        Self::checked(BinaryGrid { width, height, black })
    }

    fn checked(grid: BinaryGrid) -> Result<BinaryGrid, ShapeError> {
        if grid.black_count() == 0 {
            return Err(err(None, None, "the shape has no black cells: the robots would have nothing to form"));
        }
        Ok(grid)
    }

    /// Each cell becomes a `k`×`k` block: a finer grid of the same drawing.
    /// Finer cells make the shape-stabilizing force smoother (its set of
    /// black cells within r_avoid changes in smaller steps).
    pub fn upscale(&self, k: usize) -> BinaryGrid {
        let k = k.max(1);
        let (width, height) = (self.width * k, self.height * k);
        let black = (0..width * height).map(|i| self.get((i % width) / k, (i / width) / k)).collect();
        BinaryGrid { width, height, black }
    }

    /// Number of 8-connected components of black cells. The algorithm needs
    /// one: robots cannot sense cells across a gap.
    pub fn components(&self) -> usize {
        let mut seen = vec![false; self.black.len()];
        let mut count = 0;
        let mut stack = Vec::new();
        for start in 0..self.black.len() {
            if !self.black[start] || seen[start] {
                continue;
            }
            count += 1;
            seen[start] = true;
            stack.push(start);
            while let Some(c) = stack.pop() {
                let (x, y) = ((c % self.width) as i64, (c / self.width) as i64);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= self.width as i64 || ny >= self.height as i64 {
                            continue;
                        }
                        let k = ny as usize * self.width + nx as usize;
                        if self.black[k] && !seen[k] {
                            seen[k] = true;
                            stack.push(k);
                        }
                    }
                }
            }
        }
        count
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_rows_flip_so_y_points_up() {
        let g = BinaryGrid::parse_ascii("; a comment\n#..\n.#.\n").unwrap();
        assert_eq!((g.width, g.height), (3, 2));
        assert!(g.get(0, 1) && g.get(1, 0) && !g.get(0, 0));
        assert_eq!(g.components(), 1);
    }

    #[test]
    fn ascii_errors_point_at_the_cell() {
        let e = BinaryGrid::parse_ascii("##.\n#x.\n").unwrap_err();
        assert_eq!((e.line, e.column), (Some(2), Some(2)));
        let e = BinaryGrid::parse_ascii("##.\n#.\n").unwrap_err();
        assert_eq!(e.line, Some(2));
        assert!(e.message.contains("equally wide"));
        let e = BinaryGrid::parse_ascii("...\n...\n").unwrap_err();
        assert!(e.message.contains("no black cells"));
        assert!(BinaryGrid::parse_ascii("").is_err());
    }

    #[test]
    fn upscale_repeats_cells() {
        let g = BinaryGrid::parse_ascii("#.\n").unwrap().upscale(2);
        assert_eq!((g.width, g.height), (4, 2));
        assert_eq!(g.black, vec![true, true, false, false, true, true, false, false]);
        assert_eq!(g.black_count(), 4);
    }

    #[test]
    fn two_islands_are_two_components() {
        let g = BinaryGrid::parse_ascii("#..#\n#..#\n").unwrap();
        assert_eq!(g.components(), 2);
    }

    fn encode_png(w: u32, h: u32, gray: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header().unwrap().write_image_data(gray).unwrap();
        out
    }

    #[test]
    fn png_blocks_become_cells() {
        // 4x2 pixels, 2-pixel cells: left block dark (3 of 4), right block light.
        #[rustfmt::skip]
        let px = [0, 0, 255, 0,
                  0, 255, 255, 255];
        let g = BinaryGrid::parse_png(&encode_png(4, 2, &px), 2).unwrap();
        assert_eq!((g.width, g.height), (2, 1));
        assert_eq!(g.black, vec![true, false]);
        assert!(BinaryGrid::parse_png(b"not a png", 1).unwrap_err().message.contains("PNG"));
        assert!(BinaryGrid::parse_png(&encode_png(2, 2, &[255; 4]), 1).is_err());
    }
}
