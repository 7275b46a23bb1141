//! Reading little-endian fields from a packet's data part, as the SIP and CONFIG decoders do.

/// Reads little-endian fields from a packet's data part, ARIA-style: a field that does not fit in
/// what remains reads as `None` and consumes nothing. The SIP and CONFIG decoders share it.
pub(crate) struct DataReader<'a> {
    /// The data part.
    pub(crate) data: &'a [u8],
    /// The next byte to read.
    pub(crate) pos: usize,
}

impl<'a> DataReader<'a> {
    /// A reader at the start of `data`.
    pub(crate) fn new(data: &'a [u8]) -> DataReader<'a> {
        DataReader { data, pos: 0 }
    }

    /// Bytes not read yet.
    pub(crate) fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    /// The next `N` bytes.
    pub(crate) fn bytes<const N: usize>(&mut self) -> Option<[u8; N]> {
        let b: [u8; N] = self
            .data
            .get(self.pos..self.pos.saturating_add(N))?
            .try_into()
            .ok()?;
        self.pos += N;
        Some(b)
    }

    /// The next byte.
    pub(crate) fn u8(&mut self) -> Option<u8> {
        self.bytes::<1>().map(|[b]| b)
    }

    /// The next little-endian u16.
    pub(crate) fn u16(&mut self) -> Option<u16> {
        self.bytes().map(u16::from_le_bytes)
    }

    /// The next little-endian i16.
    pub(crate) fn i16(&mut self) -> Option<i16> {
        self.bytes().map(i16::from_le_bytes)
    }
}
