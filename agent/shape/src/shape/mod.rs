//! Target shapes as users draw them: ASCII grids and PNG images, read into a
//! binary grid with y pointing up.

mod chunks;

pub use chunks::{
    AncillaryError, ChunkError, ChunkOrderError, ChunkSizeError, IhdrError, PaletteError, PngCheckError, check_png,
};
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

impl std::error::Error for ShapeError {}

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
    ///
    /// The file is untrusted: its chunk list is checked here first (see
    /// [`check_png`]) because the png crate panics on some malformed files,
    /// and the decode itself runs under `catch_unwind` in case it panics on
    /// something the check does not know of. Every error reads `not a
    /// readable PNG: <what is wrong>`, in words.
    pub fn parse_png(bytes: &[u8], cell_px: usize) -> Result<BinaryGrid, ShapeError> {
        if cell_px == 0 {
            return Err(err(None, None, "png_cell_px must be at least 1"));
        }
        check_png(bytes).map_err(unreadable)?;
        guarded(|| Self::decode_png(bytes, cell_px))
    }

    fn decode_png(bytes: &[u8], cell_px: usize) -> Result<BinaryGrid, ShapeError> {
        let mut decoder = png::Decoder::new(bytes);
        decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        // Metadata a shape does not use: not parsed at all, so it cannot fail.
        decoder.set_ignore_text_chunk(true);
        decoder.set_ignore_iccp_chunk(true);
        let mut reader = decoder.read_info().map_err(|e| unreadable(png_words(&e)))?;
        let (w0, h0) = (reader.info().width as u64, reader.info().height as u64);
        if w0 * h0 > MAX_PIXELS {
            return Err(err(None, None, format!("image is {w0}x{h0} pixels; shapes are at most {MAX_PIXELS} pixels")));
        }
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).map_err(|e| unreadable(png_words(&e)))?;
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

/// A PNG error: `not a readable PNG: <what>`.
fn unreadable(what: impl fmt::Display) -> ShapeError {
    err(None, None, format!("not a readable PNG: {what}"))
}

/// Runs the png crate's decode so that a panic in it (a bug the chunk check
/// does not know of) becomes an error instead of ending the process, and
/// without the panic's report on stderr. With `panic = "abort"` this could
/// not catch anything; the workspace unwinds (no `panic` in its profiles),
/// and [`check_png`] refuses every file known to panic the crate, so this is
/// the last line only.
fn guarded<T>(decode: impl FnOnce() -> Result<T, ShapeError>) -> Result<T, ShapeError> {
    use std::cell::Cell;
    use std::panic::{self, AssertUnwindSafe};
    thread_local! {
        static QUIET: Cell<bool> = const { Cell::new(false) };
    }
    static HOOK: std::sync::Once = std::sync::Once::new();
    // One hook for the process, silent only on a thread that is decoding:
    // every other panic is reported by whatever hook was there before.
    HOOK.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
    let was = QUIET.with(|q| q.replace(true));
    let result = panic::catch_unwind(AssertUnwindSafe(decode));
    QUIET.with(|q| q.set(was));
    result.unwrap_or_else(|payload| {
        let why = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "no reason given".into());
        Err(unreadable(format!("the PNG decoder failed on it ({why})")))
    })
}

/// The png crate's error in plain words. Its own text has Rust Debug dumps
/// (`ChunkType { type: IDAT, critical: true, .. }`, `BadCodeLengthHuffmanTree`)
/// and its detail is private, so its text is matched; [`check_png`] has
/// already refused the structural errors, leaving mostly the image data.
fn png_words(e: &png::DecodingError) -> String {
    match e {
        png::DecodingError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            "it ends before its image is complete".into()
        }
        png::DecodingError::IoError(io) => format!("it could not be read: {}", plain(&io.to_string())),
        png::DecodingError::LimitsExceeded => "decoding it would take more memory than a shape may use".into(),
        png::DecodingError::Parameter(p) => format!("the decoder refused it: {}", plain(&p.to_string())),
        png::DecodingError::Format(f) => format_words(&f.to_string()),
    }
}

/// The words for the png crate's `FormatError` text.
fn format_words(text: &str) -> String {
    // The chunk named in a `ChunkType { type: IDAT, .. }` dump.
    let chunk = text.find("type: ").and_then(|i| {
        let rest = &text[i + 6..];
        let raw = &rest[..rest.find([',', ' ', '}']).unwrap_or(rest.len())];
        (raw.len() == 4 && raw.bytes().all(|b| b.is_ascii_alphabetic())).then_some(raw)
    });
    let its = |what: &str| match chunk {
        Some(n) => format!("its {n} chunk {what}"),
        None => format!("a chunk {what}"),
    };
    if let Some(detail) = text.strip_prefix("Corrupt deflate stream.") {
        let why = match detail.trim() {
            "WrongChecksum" => "the checksum of the compressed data does not match",
            "BadZlibHeader" => "the zlib header is not valid",
            "InsufficientInput" => "the compressed data ends too early",
            "ExtraInput" => "there is data after the end of the compressed stream",
            _ => "the compressed data is not a valid deflate stream",
        };
        return format!("its image data is damaged ({why})");
    }
    if text.starts_with("CRC error") {
        its("is damaged (checksum)")
    } else if text.contains("appeared before IHDR") {
        match chunk {
            Some(n) => format!("a chunk appears before IHDR (a {n} chunk comes first)"),
            None => "a chunk appears before IHDR".into(),
        }
    } else if text.contains("must appear at most once") {
        its("appears more than once")
    } else if text.starts_with("Chunk is too short") {
        its("is too short")
    } else if text.contains("is invalid after IDAT") {
        its("comes after the image data (IDAT)")
    } else if text.contains("is invalid before PLTE") {
        its("comes before PLTE")
    } else if text.contains("is invalid after PLTE") {
        its("comes after PLTE")
    } else if text.contains("must appear between PLTE and IDAT") {
        its("must come between PLTE and IDAT")
    } else if text.starts_with("Unexpected restart of") {
        "its image data chunks are not consecutive".into()
    } else if text.contains("does not have enough data for image") {
        "its image data is shorter than the image".into()
    } else if text.starts_with("IDAT or fdAT chunk is missing") {
        "it has no image data (IDAT chunk)".into()
    } else if text.starts_with("Invalid PNG signature") {
        "it does not start with the 8-byte PNG signature".into()
    } else if text.starts_with("Missing palette") {
        "it is a palette image without a PLTE chunk".into()
    } else if text.starts_with("Invalid image dimensions") {
        "its width or height is 0".into()
    } else {
        plain(text)
    }
}

/// Text with any `Name { .. }` Debug dump cut down to the chunk name it
/// holds, if any, the first letter lower case and no final full stop.
fn plain(text: &str) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(open) = rest.find(" {") {
        // The dump starts at the word before ` {`.
        let start = rest[..open].rfind(' ').map_or(0, |i| i + 1);
        let Some(close) = rest[open..].find('}') else { break };
        let inner = &rest[open + 2..open + close];
        out.push_str(&rest[..start]);
        if let Some(i) = inner.find("type: ") {
            let name = inner[i + 6..].split([',', ' ']).next().unwrap_or("");
            out.push_str(name);
        } else {
            out.push_str(rest[start..open].trim());
        }
        rest = &rest[open + close + 1..];
    }
    out.push_str(rest);
    let out = out.trim().trim_end_matches('.');
    let mut chars = out.chars();
    match chars.next() {
        Some(c) => c.to_lowercase().chain(chars).collect(),
        None => "the PNG decoder gave no reason".into(),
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

#[cfg(test)]
mod png_tests {
    use super::chunks::{PNG_SIGNATURE, crc32};
    use super::*;

    /// One chunk with its right CRC.
    fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend(kind);
        out.extend(data);
        out.extend(crc32(&[kind, data]).to_be_bytes());
        out
    }

    fn png_of(chunks: &[Vec<u8>]) -> Vec<u8> {
        let mut out = PNG_SIGNATURE.to_vec();
        for c in chunks {
            out.extend(c);
        }
        out
    }

    fn ihdr(w: u32, h: u32, depth: u8, colour: u8, interlace: u8) -> Vec<u8> {
        let mut d = w.to_be_bytes().to_vec();
        d.extend(h.to_be_bytes());
        d.extend([depth, colour, 0, 0, interlace]);
        chunk(b"IHDR", &d)
    }

    /// zlib of `raw` in stored (uncompressed) deflate blocks.
    fn zlib(raw: &[u8]) -> Vec<u8> {
        let mut out = vec![0x78, 0x01, 1];
        out.extend((raw.len() as u16).to_le_bytes());
        out.extend((!(raw.len() as u16)).to_le_bytes());
        out.extend(raw);
        let (mut a, mut b) = (1u32, 0u32);
        for &x in raw {
            a = (a + x as u32) % 65521;
            b = (b + a) % 65521;
        }
        out.extend(((b << 16) | a).to_be_bytes());
        out
    }

    /// A 1x1 palette image whose one pixel is entry 0, with `plte` as its
    /// PLTE chunk's data.
    fn paletted(plte: &[u8]) -> Vec<u8> {
        png_of(&[ihdr(1, 1, 8, 3, 0), chunk(b"PLTE", plte), chunk(b"IDAT", &zlib(&[0, 0])), chunk(b"IEND", b"")])
    }

    fn message(bytes: &[u8]) -> String {
        let e = BinaryGrid::parse_png(bytes, 1).unwrap_err();
        assert!(e.message.starts_with("not a readable PNG: "), "{}", e.message);
        assert!(
            !e.message.contains("ChunkType") && !e.message.contains('{') && !e.message.contains("critical:"),
            "Debug text: {}",
            e.message
        );
        e.message
    }

    #[test]
    fn crc_is_the_png_one() {
        // IEND's CRC in every PNG.
        assert_eq!(crc32(&[b"IEND", b""]), 0xae42_6082);
    }

    #[test]
    fn a_good_palette_image_reads() {
        // Entry 0 black: one black cell.
        let g = BinaryGrid::parse_png(&paletted(&[0, 0, 0, 255, 255, 255]), 1).unwrap();
        assert_eq!(g.black, vec![true]);
        // 256 entries, the most there may be, and a tRNS for some of them.
        let mut plte = vec![0u8; 768];
        plte[3..].fill(255);
        let png = png_of(&[
            ihdr(1, 1, 8, 3, 0),
            chunk(b"PLTE", &plte),
            chunk(b"tRNS", &[255, 0]),
            chunk(b"IDAT", &zlib(&[0, 0])),
            chunk(b"IEND", b""),
        ]);
        assert_eq!(BinaryGrid::parse_png(&png, 1).unwrap().black, vec![true]);
    }

    #[test]
    fn a_palette_of_257_entries_is_an_error_not_a_panic() {
        // png 0.17 indexes past its 256-entry table (palette.rs:68) on this.
        let m = message(&paletted(&[0; 771]));
        assert!(m.contains("PLTE") && m.contains("257 entries") && m.contains("1 to 256"), "{m}");
    }

    #[test]
    fn a_palette_not_in_triples_is_an_error_not_a_panic() {
        // 4 bytes: png 0.17 slices [0..3] of a 1-byte rest.
        let m = message(&paletted(&[0; 4]));
        assert!(m.contains("PLTE") && m.contains("multiple of 3"), "{m}");
        // 770 bytes: 256 entries and 2 bytes over, past the table again.
        assert!(message(&paletted(&[0; 770])).contains("multiple of 3"));
        assert!(message(&paletted(&[])).contains("0 entries"));
    }

    #[test]
    fn the_fuzz_case_of_300_entries_interlaced_is_an_error() {
        // Fuzz case 1675: 1000x3, colour 3, depth 4, interlaced, 300 entries.
        let row = [0u8; 501];
        let raw: Vec<u8> = (0..3 * 7).flat_map(|_| row).collect();
        let png = png_of(&[
            ihdr(1000, 3, 4, 3, 1),
            chunk(b"PLTE", &[7; 900]),
            chunk(b"IDAT", &zlib(&raw)),
            chunk(b"IEND", b""),
        ]);
        assert!(message(&png).contains("300 entries"));
    }

    /// The starfish-like seed the fuzz test mutates: 4x4 gray, one IDAT.
    fn seed() -> Vec<u8> {
        let raw: Vec<u8> = (0..4).flat_map(|_| [0u8, 0, 0, 255, 255]).collect();
        png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &zlib(&raw)), chunk(b"IEND", b"")])
    }

    #[test]
    fn the_seed_reads() {
        let g = BinaryGrid::parse_png(&seed(), 1).unwrap();
        assert_eq!((g.width, g.height, g.black_count()), (4, 4, 8));
    }

    #[test]
    fn broken_checksums_name_the_chunk_in_words() {
        // Fuzz case 1366: a bit flipped inside IDAT, its CRC left as it was.
        let mut png = seed();
        png[8 + 25 + 8 + 3] ^= 1;
        let m = message(&png);
        assert!(m.ends_with("its IDAT chunk (at byte 33) is damaged (checksum)"), "{m}");
        let mut png = seed();
        png[8 + 8 + 2] ^= 0x10;
        assert!(message(&png).contains("its IHDR chunk (at byte 8) is damaged (checksum)"));
    }

    #[test]
    fn chunk_order_errors_are_words() {
        // Fuzz case 226: IHDR's name damaged to I\x80DR.
        let mut png = seed();
        png[13] = 0x80;
        let m = message(&png);
        assert!(m.contains("no valid name") && m.contains("49 80 44 52"), "{m}");
        // A chunk before IHDR.
        let raw: Vec<u8> = (0..4).flat_map(|_| [0u8, 0, 0, 255, 255]).collect();
        let png = png_of(&[chunk(b"JHDR", &[0; 13]), ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &zlib(&raw))]);
        assert!(message(&png).contains("a chunk appears before IHDR: the first chunk is JHDR"));
        // Fuzz case 575: IHDR twice.
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &zlib(&raw)), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("more than one IHDR chunk"));
        // Fuzz case 1906: IHDR cut to 6 bytes, CRC made right.
        let png = png_of(&[chunk(b"IHDR", &[0, 0, 0, 4, 0, 0]), chunk(b"IDAT", &zlib(&raw)), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("its IHDR chunk is 6 bytes long, not 13"));
        // IDAT, something else, IDAT.
        let z = zlib(&raw);
        let png = png_of(&[
            ihdr(4, 4, 8, 0, 0),
            chunk(b"IDAT", &z[..5]),
            chunk(b"tEXt", b"a\0b"),
            chunk(b"IDAT", &z[5..]),
            chunk(b"IEND", b""),
        ]);
        assert!(message(&png).contains("not consecutive"));
        // No PLTE for a palette image; no IDAT; no IEND; bytes after IEND.
        let png = png_of(&[ihdr(1, 1, 8, 3, 0), chunk(b"IDAT", &zlib(&[0, 0])), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("without a PLTE chunk"));
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("no image data"));
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &z)]);
        assert!(message(&png).contains("without an IEND chunk"));
        let mut png = seed();
        png.push(0);
        assert!(message(&png).contains("1 bytes after its IEND chunk"));
        // Cut inside a chunk, and inside a chunk header.
        let png = seed();
        assert!(message(&png[..45]).contains("cut short inside its IDAT chunk"));
        assert!(message(&png[..8 + 25 + 3]).contains("middle of a chunk header"));
        assert!(message(b"not a png").contains("PNG signature"));
        // An unknown critical chunk; an animation chunk.
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"ABCD", b""), chunk(b"IDAT", &z), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("ABCD chunk, which is marked critical"));
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"acTL", &[0; 8]), chunk(b"IDAT", &z), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("animated PNG"));
        // An unknown ancillary chunk is skipped.
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"abCd", b"x"), chunk(b"IDAT", &z), chunk(b"IEND", b"")]);
        assert!(BinaryGrid::parse_png(&png, 1).is_ok());
    }

    #[test]
    fn header_values_are_checked_in_words() {
        let raw = zlib(&[0, 0]);
        let read = |ihdr: Vec<u8>| message(&png_of(&[ihdr, chunk(b"IDAT", &raw), chunk(b"IEND", b"")]));
        assert!(read(ihdr(0, 1, 8, 0, 0)).contains("0x1 pixels"));
        assert!(read(ihdr(1, 1, 8, 7, 0)).contains("colour type 7"));
        assert!(read(ihdr(1, 1, 4, 2, 0)).contains("bit depth 4, which a RGB image"));
        assert!(read(ihdr(1, 1, 16, 3, 0)).contains("bit depth 16"));
        assert!(read(ihdr(1, 1, 8, 0, 2)).contains("interlace method 2"));
        let mut h = ihdr(1, 1, 8, 0, 0);
        h[8 + 10] = 1;
        let crc = crc32(&[b"IHDR", &h[8..21]]);
        h[21..25].copy_from_slice(&crc.to_be_bytes());
        assert!(read(h).contains("compression method 1"));
    }

    #[test]
    fn transparency_and_palette_rules() {
        let idat = chunk(b"IDAT", &zlib(&[0, 0]));
        let iend = chunk(b"IEND", b"");
        let p = chunk(b"PLTE", &[0; 6]);
        let m = message(&png_of(&[ihdr(1, 1, 8, 3, 0), chunk(b"tRNS", &[0]), p.clone(), idat.clone(), iend.clone()]));
        assert!(m.contains("tRNS chunk comes before its PLTE"), "{m}");
        let m =
            message(&png_of(&[ihdr(1, 1, 8, 3, 0), p.clone(), chunk(b"tRNS", &[0; 3]), idat.clone(), iend.clone()]));
        assert!(m.contains("3 entries, more than the 2"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 6, 0), chunk(b"tRNS", &[0; 6]), idat.clone(), iend.clone()]));
        assert!(m.contains("already carry transparency"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 0, 0), p.clone(), idat.clone(), iend.clone()]));
        assert!(m.contains("grayscale image"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 3, 0), p.clone(), p.clone(), idat.clone(), iend.clone()]));
        assert!(m.contains("more than one PLTE"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 3, 0), idat.clone(), p.clone(), iend.clone()]));
        assert!(m.contains("without a PLTE"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 2, 0), idat.clone(), p.clone(), iend.clone()]));
        assert!(m.contains("PLTE chunk comes after the image data"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 0, 0), chunk(b"sRGB", &[9]), idat.clone(), iend.clone()]));
        assert!(m.contains("rendering intent 9"), "{m}");
        let m = message(&png_of(&[ihdr(1, 1, 8, 0, 0), idat.clone(), chunk(b"gAMA", &[0; 4]), iend.clone()]));
        assert!(m.contains("gAMA chunk comes after the image data"), "{m}");
    }

    #[test]
    fn damaged_image_data_is_words_not_a_debug_name() {
        // A right CRC over a deflate stream with a bad block type (3).
        let bad = [0x78, 0x01, 0b111, 0, 0, 0, 0];
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &bad), chunk(b"IEND", b"")]);
        let m = message(&png);
        assert!(m.contains("its image data is damaged"), "{m}");
        // A bad zlib header.
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &[0x78, 0x02, 1, 0, 0]), chunk(b"IEND", b"")]);
        assert!(message(&png).contains("zlib header"));
        // Too little image data for 4x4 pixels.
        let png = png_of(&[ihdr(4, 4, 8, 0, 0), chunk(b"IDAT", &zlib(&[0, 0, 0])), chunk(b"IEND", b"")]);
        let m = message(&png);
        assert!(m.contains("image data"), "{m}");
    }

    #[test]
    fn the_crates_debug_text_becomes_words() {
        let t = "CRC error: expected 0x521d78c0 have 0xa3c77d6a while decoding ChunkType { type: IDAT, critical: true, private: false, reserved: false, safecopy: false } chunk.";
        assert_eq!(format_words(t), "its IDAT chunk is damaged (checksum)");
        let t = "ChunkType { type: JHDR, critical: true, private: false, reserved: false, safecopy: false } chunk appeared before IHDR chunk";
        assert_eq!(format_words(t), "a chunk appears before IHDR (a JHDR chunk comes first)");
        assert_eq!(
            format_words("Corrupt deflate stream. BadCodeLengthHuffmanTree"),
            "its image data is damaged (the compressed data is not a valid deflate stream)"
        );
        let t =
            "Chunk ChunkType { type: sBIT, critical: false, private: false, reserved: false, safecopy: false } is odd.";
        assert_eq!(format_words(t), "chunk sBIT is odd");
        assert_eq!(plain("Thing Foo { a: 1 } broke."), "thing Foo broke");
    }

    #[test]
    fn a_panic_in_the_decoder_becomes_an_error() {
        let r: Result<(), ShapeError> = guarded(|| panic!("index out of bounds: the len is 0 but the index is 0"));
        let e = r.unwrap_err();
        assert_eq!(
            e.message,
            "not a readable PNG: the PNG decoder failed on it (index out of bounds: the len is 0 but the index is 0)"
        );
        let r: Result<(), ShapeError> = guarded(|| panic!("{}", String::from("owned")));
        assert!(r.unwrap_err().message.contains("(owned)"));
        // What the decode returns passes through.
        assert_eq!(guarded(|| Ok(1)), Ok(1));
        assert_eq!(guarded::<()>(|| Err(unreadable("x"))).unwrap_err().message, "not a readable PNG: x");
    }

    #[test]
    fn the_shipped_shapes_still_read() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/shapes");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "png") {
                let bytes = std::fs::read(&path).unwrap();
                assert_eq!(check_png(&bytes), Ok(()), "{}", path.display());
                BinaryGrid::parse_png(&bytes, 4).unwrap();
                n += 1;
            }
        }
        assert!(n > 0);
    }
}
