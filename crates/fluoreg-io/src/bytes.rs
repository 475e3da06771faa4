//! Fixed-width numbers read from a byte slice in a file's byte order: one reader for every
//! binary header and data block of the hand-written parsers.

/// Bytes and their byte order (`big`: most significant first).
#[derive(Clone, Copy)]
pub(crate) struct Fields<'a> {
    pub bytes: &'a [u8],
    pub big: bool,
}

macro_rules! field {
    ($name:ident, $t:ty) => {
        /// The number at byte offset `at` (the caller keeps `at` in range).
        pub fn $name(&self, at: usize) -> $t {
            let a = self.bytes[at..at + std::mem::size_of::<$t>()]
                .try_into()
                .expect("a slice of the type's size");
            if self.big {
                <$t>::from_be_bytes(a)
            } else {
                <$t>::from_le_bytes(a)
            }
        }
    };
}

impl Fields<'_> {
    field!(u16, u16);
    field!(i16, i16);
    field!(u32, u32);
    field!(i32, i32);
    field!(u64, u64);
    field!(i64, i64);
    field!(f32, f32);
    field!(f64, f64);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_byte_orders() {
        let b = [0x12, 0x34, 0x56, 0x78];
        assert_eq!(
            Fields {
                bytes: &b,
                big: true
            }
            .u16(0),
            0x1234
        );
        assert_eq!(
            Fields {
                bytes: &b,
                big: false
            }
            .u16(2),
            0x7856
        );
        assert_eq!(
            Fields {
                bytes: &b,
                big: true
            }
            .u32(0),
            0x1234_5678
        );
        let f = 1.5f64.to_be_bytes();
        assert_eq!(
            Fields {
                bytes: &f,
                big: true
            }
            .f64(0),
            1.5
        );
    }
}
