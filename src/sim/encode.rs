//! The bytes of bincode 1's default encoding (`bincode::serialize`: fixed-width little-endian
//! integers, `u64` lengths, `u32` variant indices, a `0`/`1` byte before an option's value),
//! written by a serializer made for one job: the world's snapshot at every replayed step.
//!
//! bincode's own serializer, over any `io::Write`, returns boxed errors from every field and
//! its calls stayed calls in a replay profile (`glam::Vec3::serialize`, `serialize_f32`): a
//! 14 KB snapshot of thousands of 4-byte fields cost about a third of a step. Here every method
//! appends to a `Vec<u8>` and cannot fail but for a sequence of unknown length, which bincode
//! refuses too, so the compiler inlines the walk over the state. The bytes are bincode's:
//! `snapshot_encoder_writes_bincodes_bytes` compares them on worlds in many states, and the
//! golden world hashes are of these bytes.

use serde::ser::{self, Serialize};

/// Appends the bincode 1 encoding of `value` to `out`.
pub fn bincode_into<T: Serialize + ?Sized>(
    value: &T,
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    value.serialize(&mut Encoder { out })
}

/// Why a value has no bincode 1 encoding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EncodeError {
    /// A sequence or map that did not say its length up front.
    UnknownLength,
    /// A `Serialize` impl reported an error of its own.
    Custom(String),
}

impl std::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EncodeError::UnknownLength => write!(f, "a sequence or map of unknown length"),
            EncodeError::Custom(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for EncodeError {}

impl ser::Error for EncodeError {
    fn custom<M: std::fmt::Display>(msg: M) -> Self {
        EncodeError::Custom(msg.to_string())
    }
}

struct Encoder<'a> {
    out: &'a mut Vec<u8>,
}

impl Encoder<'_> {
    #[inline(always)]
    fn put<const N: usize>(&mut self, bytes: [u8; N]) {
        self.out.extend_from_slice(&bytes);
    }

    #[inline(always)]
    fn len(&mut self, len: Option<usize>) -> Result<(), EncodeError> {
        let len = len.ok_or(EncodeError::UnknownLength)?;
        self.put((len as u64).to_le_bytes());
        Ok(())
    }
}

type Done = Result<(), EncodeError>;

impl<'a, 'b> ser::Serializer for &'a mut Encoder<'b> {
    type Ok = ();
    type Error = EncodeError;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Self;
    type SerializeMap = Self;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;

    #[inline(always)]
    fn serialize_bool(self, v: bool) -> Done {
        self.put([v as u8]);
        Ok(())
    }
    #[inline(always)]
    fn serialize_i8(self, v: i8) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_i16(self, v: i16) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_i32(self, v: i32) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_i64(self, v: i64) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_i128(self, v: i128) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_u8(self, v: u8) -> Done {
        self.put([v]);
        Ok(())
    }
    #[inline(always)]
    fn serialize_u16(self, v: u16) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_u32(self, v: u32) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_u64(self, v: u64) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_u128(self, v: u128) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_f32(self, v: f32) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_f64(self, v: f64) -> Done {
        self.put(v.to_le_bytes());
        Ok(())
    }
    #[inline]
    fn serialize_char(self, v: char) -> Done {
        // bincode 1 writes a char as its UTF-8 bytes, without a length.
        let mut buf = [0u8; 4];
        self.out
            .extend_from_slice(v.encode_utf8(&mut buf).as_bytes());
        Ok(())
    }
    #[inline]
    fn serialize_str(self, v: &str) -> Done {
        self.serialize_bytes(v.as_bytes())
    }
    #[inline]
    fn serialize_bytes(self, v: &[u8]) -> Done {
        self.len(Some(v.len()))?;
        self.out.extend_from_slice(v);
        Ok(())
    }
    #[inline(always)]
    fn serialize_none(self) -> Done {
        self.put([0u8]);
        Ok(())
    }
    #[inline(always)]
    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> Done {
        self.put([1u8]);
        value.serialize(self)
    }
    #[inline(always)]
    fn serialize_unit(self) -> Done {
        Ok(())
    }
    #[inline(always)]
    fn serialize_unit_struct(self, _: &'static str) -> Done {
        Ok(())
    }
    #[inline(always)]
    fn serialize_unit_variant(self, _: &'static str, index: u32, _: &'static str) -> Done {
        self.put(index.to_le_bytes());
        Ok(())
    }
    #[inline(always)]
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _: &'static str, value: &T) -> Done {
        value.serialize(self)
    }
    #[inline(always)]
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        index: u32,
        _: &'static str,
        value: &T,
    ) -> Done {
        self.put(index.to_le_bytes());
        value.serialize(self)
    }
    #[inline(always)]
    fn serialize_seq(self, len: Option<usize>) -> Result<Self, EncodeError> {
        self.len(len)?;
        Ok(self)
    }
    #[inline(always)]
    fn serialize_tuple(self, _: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    #[inline(always)]
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    #[inline(always)]
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        index: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, EncodeError> {
        self.put(index.to_le_bytes());
        Ok(self)
    }
    #[inline(always)]
    fn serialize_map(self, len: Option<usize>) -> Result<Self, EncodeError> {
        self.len(len)?;
        Ok(self)
    }
    #[inline(always)]
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, EncodeError> {
        Ok(self)
    }
    #[inline(always)]
    fn serialize_struct_variant(
        self,
        _: &'static str,
        index: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, EncodeError> {
        self.put(index.to_le_bytes());
        Ok(self)
    }
    fn is_human_readable(&self) -> bool {
        false
    }
}

/// The compound forms: elements and fields follow one another with nothing between them.
macro_rules! compound {
    ($trait:ident, $method:ident $(, $key:ident)?) => {
        impl<'a, 'b> ser::$trait for &'a mut Encoder<'b> {
            type Ok = ();
            type Error = EncodeError;
            #[inline(always)]
            fn $method<T: Serialize + ?Sized>(&mut self, $($key: &'static str,)? value: &T) -> Done {
                value.serialize(&mut **self)
            }
            #[inline(always)]
            fn end(self) -> Done {
                Ok(())
            }
        }
    };
}

compound!(SerializeSeq, serialize_element);
compound!(SerializeTuple, serialize_element);
compound!(SerializeTupleStruct, serialize_field);
compound!(SerializeTupleVariant, serialize_field);
compound!(SerializeStruct, serialize_field, _key);
compound!(SerializeStructVariant, serialize_field, _key);

impl<'a, 'b> ser::SerializeMap for &'a mut Encoder<'b> {
    type Ok = ();
    type Error = EncodeError;
    #[inline(always)]
    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Done {
        key.serialize(&mut **self)
    }
    #[inline(always)]
    fn serialize_value<T: Serialize + ?Sized>(&mut self, value: &T) -> Done {
        value.serialize(&mut **self)
    }
    #[inline(always)]
    fn end(self) -> Done {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[derive(Serialize)]
    enum Shape {
        Unit,
        New(u16),
        Tuple(i8, f64),
        Struct { a: Option<u32>, b: Vec<char> },
    }

    /// Serialised as bytes (`serialize_bytes`), not as a sequence.
    struct Bytes(Vec<u8>);

    impl Serialize for Bytes {
        fn serialize<S: ser::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_bytes(&self.0)
        }
    }

    #[derive(Serialize)]
    struct Every {
        flags: (bool, bool),
        ints: (i16, i32, i64, i128, u8, u32, u64, u128),
        floats: [f32; 3],
        text: String,
        bytes: Bytes,
        shapes: Vec<Shape>,
        map: std::collections::BTreeMap<u8, (f32, ())>,
        none: Option<u8>,
    }

    #[test]
    fn every_serde_form_gets_bincodes_bytes() {
        let v = Every {
            flags: (true, false),
            ints: (-2, -70_000, i64::MIN, -5, 255, 7, u64::MAX, 1 << 100),
            floats: [0.5, -0.0, f32::NAN],
            text: "grip é".into(),
            bytes: Bytes(vec![1, 2, 3]),
            shapes: vec![
                Shape::Unit,
                Shape::New(9),
                Shape::Tuple(-1, 2.5),
                Shape::Struct {
                    a: Some(3),
                    b: vec!['x', '€', '🦀'],
                },
            ],
            map: [(1, (1.0, ())), (4, (-3.0, ()))].into_iter().collect(),
            none: None,
        };
        let mut ours = vec![0xAA];
        bincode_into(&v, &mut ours).unwrap();
        assert_eq!(ours[0], 0xAA, "appends, does not overwrite");
        assert_eq!(ours[1..], bincode::serialize(&v).unwrap()[..]);
    }

    /// A sequence that does not know its length, which bincode refuses as well.
    struct Unsized;

    impl Serialize for Unsized {
        fn serialize<S: ser::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            use ser::SerializeSeq;
            let mut seq = s.serialize_seq(None)?;
            seq.serialize_element(&1u8)?;
            seq.end()
        }
    }

    #[test]
    fn a_sequence_of_unknown_length_is_refused() {
        assert_eq!(
            bincode_into(&Unsized, &mut Vec::new()),
            Err(EncodeError::UnknownLength)
        );
        assert!(bincode::serialize(&Unsized).is_err());
    }
}
