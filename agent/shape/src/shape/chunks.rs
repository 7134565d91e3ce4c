//! A PNG's chunk structure, checked before the png crate decodes it: the
//! crate panics on some malformed files, and its own errors are Debug text.

pub(super) const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

/// CRC-32 (IEEE, as PNG chunks use) of `parts` in sequence.
pub(super) fn crc32(parts: &[&[u8]]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    for p in parts {
        h.update(p);
    }
    h.finalize()
}

/// Why [`check_png`] refused a PNG's structure, in words (the text after
/// `not a readable PNG: `).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PngCheckError {
    #[error("it does not start with the 8-byte PNG signature")]
    Signature,
    #[error(transparent)]
    Chunk(#[from] ChunkError),
    #[error(transparent)]
    Size(#[from] ChunkSizeError),
    #[error(transparent)]
    Ihdr(#[from] IhdrError),
    #[error(transparent)]
    Order(#[from] ChunkOrderError),
    #[error(transparent)]
    Palette(#[from] PaletteError),
    #[error(transparent)]
    Ancillary(#[from] AncillaryError),
}

/// A chunk that cannot be read: the file ends, or its length, name or CRC
/// is wrong. `number` counts chunks from 1, `at` is the chunk's byte offset.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ChunkError {
    #[error("it ends without an IEND chunk")]
    NoIend,
    #[error("it ends before its image data (there is no IDAT chunk)")]
    NoImageData,
    #[error("it ends in the middle of a chunk header (chunk {number}, at byte {at})")]
    HeaderCut { number: usize, at: usize },
    #[error("chunk {number} (at byte {at}) has no valid name: its type bytes are {hex} (hex), not four letters")]
    Name { number: usize, at: usize, hex: String },
    #[error("its {name} chunk (at byte {at}) claims {length} bytes, more than a PNG chunk may hold")]
    TooLong { name: String, at: usize, length: u32 },
    #[error("it is cut short inside its {name} chunk (at byte {at})")]
    Cut { name: String, at: usize },
    #[error("its {name} chunk (at byte {at}) is damaged (checksum)")]
    Checksum { name: String, at: usize },
}

/// A chunk whose data is not the length its type has.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("its {name} chunk is {length} bytes long, not {want}")]
pub struct ChunkSizeError {
    pub name: String,
    pub length: usize,
    pub want: usize,
}

/// IHDR's values that PNG does not define.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IhdrError {
    #[error("its IHDR chunk is {0} bytes long, not 13")]
    Length(usize),
    #[error("its IHDR chunk says the image is {width}x{height} pixels; both must be at least 1")]
    Empty { width: u32, height: u32 },
    #[error("its IHDR chunk says the image is {width}x{height} pixels; PNG allows at most 2147483647")]
    TooLarge { width: u32, height: u32 },
    #[error("its IHDR chunk names colour type {0}; PNG has 0, 2, 3, 4 and 6")]
    ColourType(u8),
    #[error(
        "its IHDR chunk names bit depth {depth}, which a {kind} image (colour type {colour}) cannot have: it takes {allowed}"
    )]
    BitDepth { depth: u8, kind: &'static str, colour: u8, allowed: String },
    #[error("its IHDR chunk names compression method {0}; PNG has only 0")]
    Compression(u8),
    #[error("its IHDR chunk names filter method {0}; PNG has only 0")]
    Filter(u8),
    #[error("its IHDR chunk names interlace method {0}; PNG has 0 (none) and 1 (Adam7)")]
    Interlace(u8),
}

/// Chunks in an order, or a number, PNG does not allow.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ChunkOrderError {
    #[error("a chunk appears before IHDR: the first chunk is {0}, and it must be IHDR")]
    BeforeIhdr(String),
    #[error("it has more than one IHDR chunk")]
    SecondIhdr,
    #[error("it has more than one {0} chunk")]
    Repeated(String),
    #[error("its {0} chunk comes after the image data (IDAT); it must come before")]
    AfterImageData(String),
    #[error("its IDAT chunks are not consecutive: another chunk comes between them")]
    SplitImageData,
    #[error("it has no image data (no IDAT chunk before IEND)")]
    NoImageData,
    #[error("there are {0} bytes after its IEND chunk, which must be the last")]
    AfterIend(usize),
    #[error("it is an animated PNG (it has an {0} chunk); a shape is one still image")]
    Animated(String),
    #[error("it has a {0} chunk, which is marked critical (first letter upper case) but is not one PNG defines")]
    UnknownCritical(String),
}

/// A palette (PLTE) or transparency (tRNS) chunk that does not fit the image.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PaletteError {
    #[error("it has a PLTE chunk, but it is a grayscale image, which has no palette")]
    Grayscale,
    #[error("its PLTE chunk is {0} bytes long, not a multiple of 3 (each palette entry is 3 bytes: red, green, blue)")]
    Length(usize),
    #[error("its PLTE chunk has {0} entries; a palette has 1 to 256")]
    Entries(usize),
    #[error("it is a palette image (colour type 3) without a PLTE chunk before its image data")]
    Missing,
    #[error("its tRNS chunk comes before its PLTE chunk; it must come after")]
    TransparencyFirst,
    #[error("its tRNS chunk has {length} entries, more than the {entries} of its palette")]
    TransparencyEntries { length: usize, entries: usize },
    #[error("it has a tRNS chunk, but its pixels already carry transparency (alpha)")]
    TransparencyWithAlpha,
}

/// A malformed ancillary chunk of those the png crate reads.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AncillaryError {
    #[error("its pHYs chunk names unit {0}; PNG has 0 (none) and 1 (metre)")]
    Unit(u8),
    #[error("its sRGB chunk names rendering intent {0}; PNG has 0 to 3")]
    RenderingIntent(u8),
}

/// Checks a PNG's structure before the png crate sees it: the signature;
/// each chunk's length, name and CRC; IHDR first, once, 13 bytes, with
/// values PNG defines; PLTE at most once, before the image data, a multiple
/// of 3 bytes and 1 to 256 entries (more, or a remainder, panics png 0.17's
/// palette expansion), and present for a palette image; tRNS fitting the
/// colour type and palette; consecutive IDAT chunks; IEND last and empty;
/// no unknown critical chunk and no animation (a shape is one still image).
/// The rules the png crate enforces on the ancillary chunks it reads (pHYs,
/// gAMA, cHRM, sRGB) are checked too, so that their errors are in words.
/// What is left for the crate to find is in the image data itself.
pub fn check_png(bytes: &[u8]) -> Result<(), PngCheckError> {
    if !bytes.starts_with(&PNG_SIGNATURE) {
        return Err(PngCheckError::Signature);
    }
    let mut at = PNG_SIGNATURE.len();
    let mut seen: Option<Seen> = None;
    for number in 1.. {
        let rest = &bytes[at..];
        let idat = seen.as_ref().is_some_and(|s| s.idat);
        let chunk = read_chunk(rest, at, number, idat)?;
        let after = rest.len() - 12 - chunk.data.len();
        match &mut seen {
            None if &chunk.kind != b"IHDR" => return Err(ChunkOrderError::BeforeIhdr(chunk.name).into()),
            None => seen = Some(Seen::new(check_ihdr(chunk.data)?)),
            Some(s) => {
                if s.next(&chunk, after)? == Step::End {
                    return Ok(());
                }
            }
        }
        at += 12 + chunk.data.len();
    }
    unreachable!("the loop returns")
}

/// Whether a PNG's chunks go on after the one just checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Step {
    More,
    End,
}

/// What [`check_png`] has seen of a PNG after its IHDR.
struct Seen {
    /// IHDR's colour type.
    colour: u8,
    /// PLTE's entries, once read.
    palette: Option<usize>,
    /// Image data has been seen; and a chunk after it.
    idat: bool,
    idat_ended: bool,
    /// The chunks that may appear once, as they appeared.
    once: Vec<[u8; 4]>,
}

impl Seen {
    fn new(colour: u8) -> Seen {
        Seen { colour, palette: None, idat: false, idat_ended: false, once: Vec::new() }
    }

    /// Checks the next chunk; `after`: the bytes that follow it.
    fn next(&mut self, c: &Chunk, after: usize) -> Result<Step, PngCheckError> {
        if self.idat && &c.kind != b"IDAT" {
            self.idat_ended = true;
        }
        match &c.kind {
            b"IHDR" => return Err(ChunkOrderError::SecondIhdr.into()),
            b"PLTE" => self.plte(c)?,
            b"tRNS" => self.trns(c)?,
            b"IDAT" => self.image_data()?,
            b"IEND" => return self.iend(c, after).map(|()| Step::End),
            b"acTL" | b"fcTL" | b"fdAT" => return Err(ChunkOrderError::Animated(c.name.clone()).into()),
            b"pHYs" | b"gAMA" | b"cHRM" | b"sRGB" => {
                self.once_before_image_data(c)?;
                check_ancillary(c)?;
            }
            kind if kind[0].is_ascii_uppercase() => return Err(ChunkOrderError::UnknownCritical(c.name.clone()).into()),
            _ => {}
        }
        Ok(Step::More)
    }

    /// A chunk that may appear at most once, before the image data.
    fn once_before_image_data(&mut self, c: &Chunk) -> Result<(), ChunkOrderError> {
        if self.once.contains(&c.kind) {
            return Err(ChunkOrderError::Repeated(c.name.clone()));
        }
        self.once.push(c.kind);
        if self.idat {
            return Err(ChunkOrderError::AfterImageData(c.name.clone()));
        }
        Ok(())
    }

    fn plte(&mut self, c: &Chunk) -> Result<(), PngCheckError> {
        self.once_before_image_data(c)?;
        if self.colour == 0 || self.colour == 4 {
            return Err(PaletteError::Grayscale.into());
        }
        let length = c.data.len();
        if !length.is_multiple_of(3) {
            return Err(PaletteError::Length(length).into());
        }
        let entries = length / 3;
        if !(1..=256).contains(&entries) {
            return Err(PaletteError::Entries(entries).into());
        }
        self.palette = Some(entries);
        Ok(())
    }

    fn trns(&mut self, c: &Chunk) -> Result<(), PngCheckError> {
        self.once_before_image_data(c)?;
        let length = c.data.len();
        match (self.colour, self.palette) {
            (0, _) => c.size(2)?,
            (2, _) => c.size(6)?,
            (3, None) => return Err(PaletteError::TransparencyFirst.into()),
            (3, Some(entries)) if length > entries => {
                return Err(PaletteError::TransparencyEntries { length, entries }.into());
            }
            (3, Some(_)) => {}
            _ => return Err(PaletteError::TransparencyWithAlpha.into()),
        }
        Ok(())
    }

    fn image_data(&mut self) -> Result<(), PngCheckError> {
        if self.idat_ended {
            return Err(ChunkOrderError::SplitImageData.into());
        }
        if self.colour == 3 && self.palette.is_none() {
            return Err(PaletteError::Missing.into());
        }
        self.idat = true;
        Ok(())
    }

    fn iend(&self, c: &Chunk, after: usize) -> Result<(), PngCheckError> {
        if !self.idat {
            return Err(ChunkOrderError::NoImageData.into());
        }
        c.size(0)?;
        if after > 0 {
            return Err(ChunkOrderError::AfterIend(after).into());
        }
        Ok(())
    }
}

/// One chunk of a PNG: its type, its name (the type as text) and its data.
struct Chunk<'a> {
    kind: [u8; 4],
    name: String,
    data: &'a [u8],
}

impl Chunk<'_> {
    /// Its data is `want` bytes long.
    fn size(&self, want: usize) -> Result<(), ChunkSizeError> {
        let length = self.data.len();
        if length == want { Ok(()) } else { Err(ChunkSizeError { name: self.name.clone(), length, want }) }
    }
}

/// Reads chunk `number` at the start of `rest` (byte `at` of the file) and
/// checks its length, name and CRC; `idat`: image data has been seen.
fn read_chunk(rest: &[u8], at: usize, number: usize, idat: bool) -> Result<Chunk<'_>, ChunkError> {
    if rest.is_empty() {
        return Err(if idat { ChunkError::NoIend } else { ChunkError::NoImageData });
    }
    if rest.len() < 8 {
        return Err(ChunkError::HeaderCut { number, at });
    }
    let length = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]);
    let kind = [rest[4], rest[5], rest[6], rest[7]];
    if !kind.iter().all(u8::is_ascii_alphabetic) {
        let hex: Vec<String> = kind.iter().map(|b| format!("{b:02x}")).collect();
        return Err(ChunkError::Name { number, at, hex: hex.join(" ") });
    }
    let name: String = kind.iter().map(|&b| b as char).collect();
    if length > 0x7fff_ffff {
        return Err(ChunkError::TooLong { name, at, length });
    }
    let length = length as usize;
    if rest.len() - 8 < length + 4 {
        return Err(ChunkError::Cut { name, at });
    }
    let data = &rest[8..8 + length];
    let stored = u32::from_be_bytes(rest[8 + length..12 + length].try_into().expect("4 bytes"));
    if crc32(&[&kind, data]) != stored {
        return Err(ChunkError::Checksum { name, at });
    }
    Ok(Chunk { kind, name, data })
}

/// The ancillary chunks the png crate reads and refuses when malformed.
fn check_ancillary(c: &Chunk) -> Result<(), PngCheckError> {
    match &c.kind {
        b"pHYs" => {
            c.size(9)?;
            if c.data[8] > 1 {
                return Err(AncillaryError::Unit(c.data[8]).into());
            }
        }
        b"gAMA" => c.size(4)?,
        b"cHRM" => c.size(32)?,
        _ => {
            c.size(1)?;
            if c.data[0] > 3 {
                return Err(AncillaryError::RenderingIntent(c.data[0]).into());
            }
        }
    }
    Ok(())
}

/// IHDR's fields, checked; its colour type.
fn check_ihdr(data: &[u8]) -> Result<u8, IhdrError> {
    if data.len() != 13 {
        return Err(IhdrError::Length(data.len()));
    }
    let width = u32::from_be_bytes(data[0..4].try_into().expect("4 bytes"));
    let height = u32::from_be_bytes(data[4..8].try_into().expect("4 bytes"));
    let (depth, colour, compression, filter, interlace) = (data[8], data[9], data[10], data[11], data[12]);
    if width == 0 || height == 0 {
        return Err(IhdrError::Empty { width, height });
    }
    if width > 0x7fff_ffff || height > 0x7fff_ffff {
        return Err(IhdrError::TooLarge { width, height });
    }
    let (kind, depths): (&str, &[u8]) = match colour {
        0 => ("grayscale", &[1, 2, 4, 8, 16]),
        2 => ("RGB", &[8, 16]),
        3 => ("palette", &[1, 2, 4, 8]),
        4 => ("grayscale with alpha", &[8, 16]),
        6 => ("RGBA", &[8, 16]),
        _ => return Err(IhdrError::ColourType(colour)),
    };
    if !depths.contains(&depth) {
        let allowed: Vec<String> = depths.iter().map(u8::to_string).collect();
        return Err(IhdrError::BitDepth { depth, kind, colour, allowed: allowed.join(", ") });
    }
    if compression != 0 {
        return Err(IhdrError::Compression(compression));
    }
    if filter != 0 {
        return Err(IhdrError::Filter(filter));
    }
    if interlace > 1 {
        return Err(IhdrError::Interlace(interlace));
    }
    Ok(colour)
}
