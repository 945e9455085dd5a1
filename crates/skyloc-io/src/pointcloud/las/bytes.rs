//! Bounds-checked little-endian reads whose errors carry the byte offset.

use crate::{Location, ParseError};

/// A view of bytes that starts at absolute file offset `base`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    base: u64,
}

impl<'a> Reader<'a> {
    /// A reader over a whole file.
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, base: 0 }
    }

    /// A reader over `bytes`, which start at file offset `base`.
    pub(crate) fn at(bytes: &'a [u8], base: u64) -> Self {
        Self { bytes, base }
    }

    /// `len` bytes at `at` (relative to this view).
    pub(crate) fn slice(&self, at: usize, len: usize) -> Result<&'a [u8], ParseError> {
        at.checked_add(len)
            .and_then(|end| self.bytes.get(at..end))
            .ok_or_else(|| {
                ParseError::new(
                    Location::Byte(self.base + at as u64),
                    format!(
                        "unexpected end of data: need {len} bytes here, {} available",
                        self.bytes.len().saturating_sub(at)
                    ),
                )
            })
    }

    /// A fixed-size array at `at`.
    pub(crate) fn array<const N: usize>(&self, at: usize) -> Result<[u8; N], ParseError> {
        let s = self.slice(at, N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        Ok(out)
    }

    pub(crate) fn u8(&self, at: usize) -> Result<u8, ParseError> {
        Ok(self.array::<1>(at)?[0])
    }

    pub(crate) fn u16(&self, at: usize) -> Result<u16, ParseError> {
        Ok(u16::from_le_bytes(self.array(at)?))
    }

    pub(crate) fn u32(&self, at: usize) -> Result<u32, ParseError> {
        Ok(u32::from_le_bytes(self.array(at)?))
    }

    pub(crate) fn u64(&self, at: usize) -> Result<u64, ParseError> {
        Ok(u64::from_le_bytes(self.array(at)?))
    }

    pub(crate) fn i64(&self, at: usize) -> Result<i64, ParseError> {
        Ok(i64::from_le_bytes(self.array(at)?))
    }

    pub(crate) fn f64(&self, at: usize) -> Result<f64, ParseError> {
        Ok(f64::from_le_bytes(self.array(at)?))
    }
}

/// A NUL-padded fixed-width text field as a string (lossy UTF-8, trailing
/// NULs and spaces removed, stopping at the first NUL).
pub(crate) fn fixed_string(field: &[u8]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    let text = field.get(..end).unwrap_or(field);
    String::from_utf8_lossy(text).trim_end().to_string()
}
