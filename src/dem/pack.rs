//! A plain binary encoding of the engine's state, for checkpoints: every value written
//! as its exact bits (little-endian), lengths as u64, nothing else. Reading back what was
//! written gives the same bits on any x86-64 machine, so a run continued from a checkpoint
//! computes what the uninterrupted run would have. Pure computation: the caller keeps the
//! bytes.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::collections::VecDeque;

/// Why bytes do not decode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Bad(pub String);

/// The read position in a byte slice.
pub struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader { bytes, at: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], Bad> {
        let end = self
            .at
            .checked_add(n)
            .filter(|e| *e <= self.bytes.len())
            .ok_or_else(|| Bad(format!("truncated at byte {}", self.at)))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    /// How many bytes have been read.
    pub fn position(&self) -> usize {
        self.at
    }
    /// Errs unless every byte was read.
    pub fn finish(&self) -> Result<(), Bad> {
        if self.at == self.bytes.len() {
            Ok(())
        } else {
            Err(Bad(format!(
                "{} bytes left over after byte {}",
                self.bytes.len() - self.at,
                self.at
            )))
        }
    }
}

/// A value that can be written as bytes and read back bit for bit.
pub trait Pack: Sized {
    fn put(&self, w: &mut Vec<u8>);
    fn get(r: &mut Reader) -> Result<Self, Bad>;
}

macro_rules! pack_int {
    ($($t:ty),*) => {$(
        impl Pack for $t {
            fn put(&self, w: &mut Vec<u8>) {
                w.extend_from_slice(&self.to_le_bytes());
            }
            fn get(r: &mut Reader) -> Result<Self, Bad> {
                let b = r.take(std::mem::size_of::<$t>())?;
                Ok(<$t>::from_le_bytes(b.try_into().expect("sized slice")))
            }
        }
    )*};
}
pack_int!(u8, u16, u32, u64, f64);

impl Pack for usize {
    fn put(&self, w: &mut Vec<u8>) {
        (*self as u64).put(w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        usize::try_from(u64::get(r)?).map_err(|_| Bad("a length beyond this machine".into()))
    }
}

/// A counter read as it stands (the state between two steps: nothing writes it then).
impl Pack for std::sync::atomic::AtomicU32 {
    fn put(&self, w: &mut Vec<u8>) {
        self.load(std::sync::atomic::Ordering::Relaxed).put(w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        u32::get(r).map(std::sync::atomic::AtomicU32::new)
    }
}

impl Pack for bool {
    fn put(&self, w: &mut Vec<u8>) {
        u8::from(*self).put(w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        match u8::get(r)? {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(Bad(format!("{b} is not a boolean"))),
        }
    }
}

impl<T: Pack, const N: usize> Pack for [T; N] {
    fn put(&self, w: &mut Vec<u8>) {
        for x in self {
            x.put(w);
        }
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        let v = (0..N).map(|_| T::get(r)).collect::<Result<Vec<T>, Bad>>()?;
        v.try_into().map_err(|_| Bad("array length".into()))
    }
}

/// A length read back, checked against the bytes left (each element takes at least one
/// byte), so damaged bytes cannot ask for a huge allocation.
fn length(r: &mut Reader) -> Result<usize, Bad> {
    let n = usize::get(r)?;
    if n > r.bytes.len() - r.at {
        return Err(Bad(format!("a length of {n} beyond the bytes left")));
    }
    Ok(n)
}

/// A length, then the elements.
fn put_all<'a, T: Pack + 'a>(n: usize, items: impl Iterator<Item = &'a T>, w: &mut Vec<u8>) {
    n.put(w);
    items.for_each(|x| x.put(w));
}

impl<T: Pack> Pack for Vec<T> {
    fn put(&self, w: &mut Vec<u8>) {
        put_all(self.len(), self.iter(), w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        let n = length(r)?;
        (0..n).map(|_| T::get(r)).collect()
    }
}

impl<T: Pack> Pack for VecDeque<T> {
    fn put(&self, w: &mut Vec<u8>) {
        put_all(self.len(), self.iter(), w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        Vec::get(r).map(VecDeque::from)
    }
}

impl<T: Pack> Pack for Option<T> {
    fn put(&self, w: &mut Vec<u8>) {
        match self {
            None => false.put(w),
            Some(x) => {
                true.put(w);
                x.put(w)
            }
        }
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        Ok(if bool::get(r)? {
            Some(T::get(r)?)
        } else {
            None
        })
    }
}

macro_rules! pack_tuple {
    ($($n:ident),+) => {
        impl<$($n: Pack),+> Pack for ($($n,)+) {
            #[allow(non_snake_case)]
            fn put(&self, w: &mut Vec<u8>) {
                let ($($n,)+) = self;
                $($n.put(w);)+
            }
            fn get(r: &mut Reader) -> Result<Self, Bad> {
                Ok(($($n::get(r)?,)+))
            }
        }
    };
}
pack_tuple!(A, B);
pack_tuple!(A, B, C);
pack_tuple!(A, B, C, D);
pack_tuple!(A, B, C, D, E);

/// Written in place of the value (to save a tuple of borrowed fields); never read.
impl<T: Pack> Pack for &T {
    fn put(&self, w: &mut Vec<u8>) {
        (*self).put(w)
    }
    fn get(_: &mut Reader) -> Result<Self, Bad> {
        Err(Bad("a borrowed value cannot be read back".into()))
    }
}

impl Pack for Vector3<f64> {
    fn put(&self, w: &mut Vec<u8>) {
        [self.x, self.y, self.z].put(w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        Ok(Vector3::from(<[f64; 3]>::get(r)?))
    }
}

impl Pack for UnitQuaternion<f64> {
    fn put(&self, w: &mut Vec<u8>) {
        let q = self.quaternion();
        [q.w, q.i, q.j, q.k].put(w)
    }
    fn get(r: &mut Reader) -> Result<Self, Bad> {
        let [qw, i, j, k] = <[f64; 4]>::get(r)?;
        // As stored: no renormalisation, which would change the bits.
        Ok(UnitQuaternion::new_unchecked(Quaternion::new(qw, i, j, k)))
    }
}

/// `Pack` for a struct, field by field in the order given (every field must be named).
macro_rules! pack_struct {
    ($t:ident { $($f:ident),* $(,)? }) => {
        impl $crate::dem::pack::Pack for $t {
            fn put(&self, w: &mut Vec<u8>) {
                let $t { $($f),* } = self;
                $($crate::dem::pack::Pack::put($f, w);)*
            }
            fn get(r: &mut $crate::dem::pack::Reader) -> Result<Self, $crate::dem::pack::Bad> {
                Ok($t { $($f: $crate::dem::pack::Pack::get(r)?),* })
            }
        }
    };
}
pub(crate) use pack_struct;

#[cfg(test)]
mod tests {
    use super::*;

    fn round<T: Pack + PartialEq + std::fmt::Debug>(x: T) {
        let mut w = Vec::new();
        x.put(&mut w);
        let mut r = Reader::new(&w);
        assert_eq!(T::get(&mut r).unwrap(), x);
        r.finish().unwrap();
    }

    #[test]
    fn values_come_back_bit_for_bit() {
        round((-0.0f64).to_bits());
        round(vec![1.0f64, f64::MIN_POSITIVE, 1e-300, -3.5, f64::INFINITY]);
        round(Some((7u32, [1u8, 2, 3])));
        round(None::<u64>);
        round(VecDeque::from(vec![(0.5, 1.5)]));
        round(Vector3::new(0.1, 0.2, 0.3));
        let mut w = Vec::new();
        f64::NAN.put(&mut w);
        assert!(f64::get(&mut Reader::new(&w)).unwrap().is_nan());
    }

    #[test]
    fn damaged_bytes_are_refused_not_trusted() {
        let mut w = Vec::new();
        vec![1u64, 2, 3].put(&mut w);
        assert!(Vec::<u64>::get(&mut Reader::new(&w[..w.len() - 1])).is_err());
        // A length far beyond the bytes: refused before allocating.
        let mut w = Vec::new();
        (u64::MAX / 2).put(&mut w);
        assert!(Vec::<u8>::get(&mut Reader::new(&w)).is_err());
        let mut w = Vec::new();
        5u8.put(&mut w);
        assert!(bool::get(&mut Reader::new(&w)).is_err());
        let mut w = Vec::new();
        1u32.put(&mut w);
        let mut r = Reader::new(&w);
        u16::get(&mut r).unwrap();
        assert!(r.finish().is_err(), "bytes left over are an error");
    }
}
