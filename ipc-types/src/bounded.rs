//! A fixed-capacity vector that is plain old data, so it can live in shared memory.

use core::fmt;
use core::marker::PhantomData;

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::de::{Deserialize, DeserializeSeed, Deserializer, SeqAccess, Visitor};
use serde::ser::{Serialize, SerializeSeq, Serializer};

/// Returned by [`Bounded::push`] when the vector is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("capacity {capacity} exceeded")]
pub struct CapacityError {
    pub capacity: usize,
}

/// Up to `N` items stored inline, with a length.
///
/// `len` is a plain field because the value may come from another process: readers never trust
/// it past `N` ([`Bounded::as_slice`] clamps), and `validate()` reports an oversized count as an error.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Bounded<T, const N: usize> {
    len: u32,
    _pad: u32,
    items: [T; N],
}

// SAFETY: `Bounded` is `repr(C)`, holds only its items inline and a length; no pointers.
unsafe impl<T: ZeroCopySend, const N: usize> ZeroCopySend for Bounded<T, N> {}
// SAFETY: all-zero bytes are an empty vector when all-zero bytes are a valid `T`.
unsafe impl<T: Zeroable, const N: usize> Zeroable for Bounded<T, N> {}

/// Item types of the [`Bounded`] vectors in wire types: plain data (`Pod`) whose size is a
/// multiple of 8 bytes and whose alignment is 8, so that a `Bounded` of them (an 8-byte header,
/// then the items) has no padding and is `Pod` itself. Implement it with [`wire_item!`].
///
/// # Safety
/// Only for `Pod` types with `size_of % 8 == 0` and `align_of == 8`.
pub unsafe trait WireItem: Pod {}

// SAFETY: `repr(C)`; `len` and `_pad` are 8 bytes and the items are 8-aligned with sizes a
// multiple of 8 (`WireItem`), so there is no padding; every field is `Pod` and the length is
// any `u32` (readers clamp it), so every bit pattern is a valid value.
unsafe impl<T: WireItem, const N: usize> Pod for Bounded<T, N> {}

/// A copy of what readers see: for types holding [`Bounded`] vectors, only their items in use.
pub trait CopyUsed {
    fn copy_used_to(&self, out: &mut Self);
}

/// [`CopyUsed`] for types without vectors inside: a plain copy.
macro_rules! copy_whole {
    ($($t:ty),* $(,)?) => {
        $(impl $crate::bounded::CopyUsed for $t {
            fn copy_used_to(&self, out: &mut Self) {
                *out = *self;
            }
        })*
    };
}
pub(crate) use copy_whole;

/// Marks types as [`WireItem`]s, checking their size and alignment at compile time.
macro_rules! wire_item {
    ($($t:ty),* $(,)?) => {
        $(
            const _: () = assert!(
                core::mem::size_of::<$t>() % 8 == 0 && core::mem::align_of::<$t>() == 8,
                concat!(stringify!($t), " must be 8-aligned with a size that is a multiple of 8")
            );
            // SAFETY: `Pod` by its derive; size and alignment asserted above.
            unsafe impl $crate::bounded::WireItem for $t {}
        )*
    };
}
pub(crate) use wire_item;

impl<T: Copy + Zeroable, const N: usize> Default for Bounded<T, N> {
    fn default() -> Self {
        Self::zeroed()
    }
}

impl<T: Copy + Zeroable, const N: usize> Bounded<T, N> {
    pub const CAPACITY: usize = N;

    /// Copies `items`; fails if there are more than `N`.
    pub fn from_slice(items: &[T]) -> Result<Self, CapacityError> {
        let mut v = Self::zeroed();
        for &item in items {
            v.push(item)?;
        }
        Ok(v)
    }

    pub fn push(&mut self, item: T) -> Result<(), CapacityError> {
        let len = self.len();
        if len >= N {
            return Err(CapacityError { capacity: N });
        }
        self.items[len] = item;
        self.len = (len + 1) as u32;
        Ok(())
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }
}

impl<T, const N: usize> Bounded<T, N> {
    /// The stored length, clamped to the capacity.
    pub fn len(&self) -> usize {
        (self.len as usize).min(N)
    }

    /// The length as written, which a malformed message may set beyond the capacity.
    pub fn raw_len(&self) -> usize {
        self.len as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn as_slice(&self) -> &[T] {
        &self.items[..self.len()]
    }

    pub fn as_mut_slice(&mut self) -> &mut [T] {
        let len = self.len();
        &mut self.items[..len]
    }

    /// Copies the length and the items in use (each with [`CopyUsed`]) into `out`, leaving the
    /// rest of `out` as it was: what a reader of `out` sees (`as_slice`, serde) then equals
    /// `self`, at a fraction of the bytes of a whole copy.
    pub fn copy_used_to(&self, out: &mut Self)
    where
        T: CopyUsed,
    {
        let len = self.len();
        out.len = len as u32;
        for (o, i) in out.items[..len].iter_mut().zip(self.as_slice()) {
            i.copy_used_to(o);
        }
    }

    /// Sets the raw length without touching items; for tests of malformed input.
    #[doc(hidden)]
    pub fn set_raw_len(&mut self, len: u32) {
        self.len = len;
    }
}

impl<T: fmt::Debug, const N: usize> fmt::Debug for Bounded<T, N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

impl<T: PartialEq, const N: usize> PartialEq for Bounded<T, N> {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<T: Serialize, const N: usize> Serialize for Bounded<T, N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let items = self.as_slice();
        let mut seq = serializer.serialize_seq(Some(items.len()))?;
        for item in items {
            seq.serialize_element(item)?;
        }
        seq.end()
    }
}

impl<'de, T, const N: usize> Deserialize<'de> for Bounded<T, N>
where
    T: Deserialize<'de> + Copy + Zeroable,
{
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct BoundedVisitor<T, const N: usize>(PhantomData<T>);
        impl<'de, T, const N: usize> Visitor<'de> for BoundedVisitor<T, N>
        where
            T: Deserialize<'de> + Copy + Zeroable,
        {
            type Value = Bounded<T, N>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a sequence of at most {N} items")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = Bounded::<T, N>::zeroed();
                while let Some(item) = seq.next_element()? {
                    out.push(item).map_err(|_| serde::de::Error::invalid_length(N + 1, &"at most the capacity"))?;
                }
                Ok(out)
            }
        }
        deserializer.deserialize_seq(BoundedVisitor::<T, N>(PhantomData))
    }

    /// Decodes straight into existing storage: a snapshot is hundreds of KiB, and building it
    /// by value would put several copies of it on the stack.
    fn deserialize_in_place<D: Deserializer<'de>>(deserializer: D, place: &mut Self) -> Result<(), D::Error> {
        struct InPlace<'a, T, const N: usize>(&'a mut Bounded<T, N>);
        struct Slot<'a, T>(&'a mut T);
        impl<'de, T: Deserialize<'de>> DeserializeSeed<'de> for Slot<'_, T> {
            type Value = ();
            fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
                T::deserialize_in_place(d, self.0)
            }
        }
        impl<'de, T, const N: usize> Visitor<'de> for InPlace<'_, T, N>
        where
            T: Deserialize<'de> + Copy + Zeroable,
        {
            type Value = ();
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a sequence of at most {N} items")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
                let v = self.0;
                v.len = 0;
                loop {
                    let len = v.len as usize;
                    if len == N {
                        // Full: anything more is an error, nothing is the end.
                        if seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                            return Err(serde::de::Error::invalid_length(N + 1, &"at most the capacity"));
                        }
                        return Ok(());
                    }
                    v.items[len] = T::zeroed();
                    if seq.next_element_seed(Slot(&mut v.items[len]))?.is_none() {
                        return Ok(());
                    }
                    v.len = (len + 1) as u32;
                }
            }
        }
        deserializer.deserialize_seq(InPlace(place))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_until_full_then_error() {
        let mut v = Bounded::<u32, 2>::default();
        assert!(v.push(1).is_ok());
        assert!(v.push(2).is_ok());
        assert_eq!(v.push(3), Err(CapacityError { capacity: 2 }));
        assert_eq!(v.as_slice(), &[1, 2]);
    }

    #[test]
    fn oversized_raw_len_is_clamped() {
        let mut v = Bounded::<u32, 2>::default();
        v.set_raw_len(9);
        assert_eq!(v.len(), 2);
        assert_eq!(v.raw_len(), 9);
    }

    #[test]
    fn postcard_round_trip_and_overflow() {
        let v = Bounded::<u32, 3>::from_slice(&[4, 5]).unwrap();
        let bytes = postcard::to_allocvec(&v).unwrap();
        let back: Bounded<u32, 3> = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(back, v);
        let too_many = postcard::to_allocvec(&vec![1u32, 2, 3, 4]).unwrap();
        assert!(postcard::from_bytes::<Bounded<u32, 3>>(&too_many).is_err());
    }
}
