//! numpy arrays as plain data: [`NdArray`] (shape, [`DType`] and the raw payload) and its
//! element types, [`ScalarKind`]; conversions to `f64` / `i64` in C order. Arrays of numpy's
//! object dtype (`'O'`) hold decoded values instead of bytes: [`ObjectArray`].

use std::fmt;
use std::sync::Arc;

use crate::error::PickleError;
use crate::value::Value;

/// Element type of a numpy array (the numeric subset of numpy's dtypes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScalarKind {
    Bool,
    I8,
    I16,
    I32,
    I64,
    U8,
    U16,
    U32,
    U64,
    F16,
    F32,
    F64,
}

impl ScalarKind {
    /// Size of one element in bytes.
    pub const fn size(self) -> usize {
        match self {
            ScalarKind::Bool | ScalarKind::I8 | ScalarKind::U8 => 1,
            ScalarKind::I16 | ScalarKind::U16 | ScalarKind::F16 => 2,
            ScalarKind::I32 | ScalarKind::U32 | ScalarKind::F32 => 4,
            ScalarKind::I64 | ScalarKind::U64 | ScalarKind::F64 => 8,
        }
    }

    /// Whether [`NdArray::to_i64`] accepts this kind (integers and booleans).
    pub const fn is_integer(self) -> bool {
        !matches!(self, ScalarKind::F16 | ScalarKind::F32 | ScalarKind::F64)
    }

    /// numpy's type code ("f8", "i4", ...).
    pub const fn code(self) -> &'static str {
        match self {
            ScalarKind::Bool => "b1",
            ScalarKind::I8 => "i1",
            ScalarKind::I16 => "i2",
            ScalarKind::I32 => "i4",
            ScalarKind::I64 => "i8",
            ScalarKind::U8 => "u1",
            ScalarKind::U16 => "u2",
            ScalarKind::U32 => "u4",
            ScalarKind::U64 => "u8",
            ScalarKind::F16 => "f2",
            ScalarKind::F32 => "f4",
            ScalarKind::F64 => "f8",
        }
    }

    pub(crate) fn from_code(code: &str) -> Option<Self> {
        Some(match code {
            "b1" | "?" => ScalarKind::Bool,
            "i1" | "b" => ScalarKind::I8,
            "i2" | "h" => ScalarKind::I16,
            "i4" | "i" => ScalarKind::I32,
            "i8" | "q" | "l" => ScalarKind::I64,
            "u1" | "B" => ScalarKind::U8,
            "u2" | "H" => ScalarKind::U16,
            "u4" | "I" => ScalarKind::U32,
            "u8" | "Q" | "L" => ScalarKind::U64,
            "f2" | "e" => ScalarKind::F16,
            "f4" | "f" => ScalarKind::F32,
            "f8" | "d" => ScalarKind::F64,
            _ => return None,
        })
    }
}

/// A numpy dtype: element kind and byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DType {
    pub kind: ScalarKind,
    /// `true` for numpy's `'>'`; `'<'`, `'|'` and native `'='` read as little-endian.
    pub big_endian: bool,
}

impl DType {
    /// Size of one element in bytes.
    pub const fn itemsize(&self) -> usize {
        self.kind.size()
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let order = if self.kind.size() == 1 {
            '|'
        } else if self.big_endian {
            '>'
        } else {
            '<'
        };
        write!(f, "{order}{}", self.kind.code())
    }
}

/// A numpy array: shape, dtype and its raw bytes (exactly `len() * itemsize`, validated).
/// Equality is logical: same shape, same element kind and the same elements in C order,
/// whatever the byte order and memory layout.
#[derive(Clone)]
pub struct NdArray {
    pub shape: Vec<usize>,
    pub dtype: DType,
    pub(crate) data: Arc<[u8]>,
    pub(crate) fortran_order: bool,
}

impl fmt::Debug for NdArray {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("NdArray")
            .field("shape", &self.shape)
            .field("dtype", &format_args!("{}", self.dtype))
            .field("fortran_order", &self.fortran_order)
            .finish_non_exhaustive()
    }
}

impl PartialEq for NdArray {
    fn eq(&self, other: &Self) -> bool {
        self.shape == other.shape
            && self.dtype.kind == other.dtype.kind
            && (self.data == other.data
                && self.dtype == other.dtype
                && self.fortran_order == other.fortran_order
                || self.canonical_bytes() == other.canonical_bytes())
    }
}

impl NdArray {
    /// A C-order little-endian float32 array of `shape` holding `values`.
    ///
    /// # Panics
    /// If `values.len()` is not the product of `shape`.
    #[track_caller]
    pub fn from_f32(shape: &[usize], values: &[f32]) -> NdArray {
        assert_eq!(values.len(), shape.iter().product::<usize>(), "NdArray::from_f32: shape and values disagree");
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        NdArray { shape: shape.to_vec(), dtype: DType { kind: ScalarKind::F32, big_endian: false }, data: Arc::from(bytes), fortran_order: false }
    }

    /// A C-order little-endian float64 array of `shape` holding `values` (`&[x]` with an
    /// empty shape is a 0-d array, as numpy's scalars and the `right` flags of HaMeR's data).
    ///
    /// # Panics
    /// If `values.len()` is not the product of `shape`.
    #[track_caller]
    pub fn from_f64(shape: &[usize], values: &[f64]) -> NdArray {
        assert_eq!(values.len(), shape.iter().product::<usize>(), "NdArray::from_f64: shape and values disagree");
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        NdArray { shape: shape.to_vec(), dtype: DType { kind: ScalarKind::F64, big_endian: false }, data: Arc::from(bytes), fortran_order: false }
    }

    /// The raw payload in C order, little-endian (what a pickle of the array stores).
    pub fn c_order_le_bytes(&self) -> Vec<u8> {
        self.canonical_bytes()
    }

    /// Number of elements (1 for a 0-d array).
    pub fn len(&self) -> usize {
        self.data.len() / self.dtype.itemsize()
    }

    /// Whether the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Whether the payload is stored column-major (numpy's `fortran_order`); the conversions
    /// below always return row-major (C) order.
    pub fn is_fortran_order(&self) -> bool {
        self.fortran_order
    }

    /// The elements as `f64` in C order, whatever the numeric dtype and byte order.
    /// `i64`/`u64` beyond 2^53 round as `as f64` does; booleans are 0 and 1.
    pub fn to_f64(&self) -> Vec<f64> {
        let be = self.dtype.big_endian;
        let raw: Vec<f64> = match self.dtype.kind {
            ScalarKind::Bool => self
                .data
                .iter()
                .map(|&b| f64::from(u8::from(b != 0)))
                .collect(),
            ScalarKind::I8 => self.data.iter().map(|&b| f64::from(b as i8)).collect(),
            ScalarKind::U8 => self.data.iter().map(|&b| f64::from(b)).collect(),
            ScalarKind::I16 => decode::<2, _>(&self.data, be, |b| f64::from(i16::from_le_bytes(b))),
            ScalarKind::U16 => decode::<2, _>(&self.data, be, |b| f64::from(u16::from_le_bytes(b))),
            ScalarKind::F16 => {
                decode::<2, _>(&self.data, be, |b| f16_to_f64(u16::from_le_bytes(b)))
            }
            ScalarKind::I32 => decode::<4, _>(&self.data, be, |b| f64::from(i32::from_le_bytes(b))),
            ScalarKind::U32 => decode::<4, _>(&self.data, be, |b| f64::from(u32::from_le_bytes(b))),
            ScalarKind::F32 => decode::<4, _>(&self.data, be, |b| f64::from(f32::from_le_bytes(b))),
            ScalarKind::I64 => decode::<8, _>(&self.data, be, |b| i64::from_le_bytes(b) as f64),
            ScalarKind::U64 => decode::<8, _>(&self.data, be, |b| u64::from_le_bytes(b) as f64),
            ScalarKind::F64 => decode::<8, _>(&self.data, be, f64::from_le_bytes),
        };
        self.c_order(raw)
    }

    /// The elements as `i64` in C order.
    ///
    /// # Errors
    /// [`PickleError::NotInteger`] for a float dtype, [`PickleError::IntegerOverflow`] for a
    /// `u64` value above `i64::MAX`.
    pub fn to_i64(&self) -> Result<Vec<i64>, PickleError> {
        let be = self.dtype.big_endian;
        let raw: Vec<i64> = match self.dtype.kind {
            ScalarKind::Bool => self.data.iter().map(|&b| i64::from(b != 0)).collect(),
            ScalarKind::I8 => self.data.iter().map(|&b| i64::from(b as i8)).collect(),
            ScalarKind::U8 => self.data.iter().map(|&b| i64::from(b)).collect(),
            ScalarKind::I16 => decode::<2, _>(&self.data, be, |b| i64::from(i16::from_le_bytes(b))),
            ScalarKind::U16 => decode::<2, _>(&self.data, be, |b| i64::from(u16::from_le_bytes(b))),
            ScalarKind::I32 => decode::<4, _>(&self.data, be, |b| i64::from(i32::from_le_bytes(b))),
            ScalarKind::U32 => decode::<4, _>(&self.data, be, |b| i64::from(u32::from_le_bytes(b))),
            ScalarKind::I64 => decode::<8, _>(&self.data, be, i64::from_le_bytes),
            ScalarKind::U64 => {
                let wide = decode::<8, _>(&self.data, be, u64::from_le_bytes);
                let mut out = Vec::with_capacity(wide.len());
                for v in wide {
                    out.push(i64::try_from(v).map_err(|_| PickleError::IntegerOverflow {
                        offset: None,
                        detail: format!("uint64 element {v} does not fit in i64"),
                    })?);
                }
                out
            }
            ScalarKind::F16 | ScalarKind::F32 | ScalarKind::F64 => {
                return Err(PickleError::NotInteger {
                    dtype: self.dtype.to_string(),
                })
            }
        };
        Ok(self.c_order(raw))
    }

    /// The elements as little-endian bytes in C order.
    fn canonical_bytes(&self) -> Vec<u8> {
        let size = self.dtype.itemsize();
        let elements: Vec<&[u8]> = self.data.chunks_exact(size).collect();
        let mut out = Vec::with_capacity(self.data.len());
        for element in self.c_order(elements) {
            let start = out.len();
            out.extend_from_slice(element);
            if self.dtype.big_endian {
                out[start..].reverse();
            }
        }
        out
    }

    /// Reorders a column-major element list into row-major order.
    fn c_order<T: Copy>(&self, raw: Vec<T>) -> Vec<T> {
        // A shape edited by the caller so that it no longer matches the data is left alone.
        let consistent = self
            .shape
            .iter()
            .try_fold(1usize, |acc, &d| acc.checked_mul(d))
            == Some(raw.len());
        if !self.fortran_order || self.shape.len() < 2 || raw.is_empty() || !consistent {
            return raw;
        }
        let ndim = self.shape.len();
        // Column-major strides: the first axis varies fastest.
        let mut strides = vec![1usize; ndim];
        for k in 1..ndim {
            strides[k] = strides[k - 1] * self.shape[k - 1];
        }
        let mut index = vec![0usize; ndim];
        let mut out = Vec::with_capacity(raw.len());
        for _ in 0..raw.len() {
            let src: usize = index.iter().zip(&strides).map(|(i, s)| i * s).sum();
            out.push(raw[src]);
            // Advance the C-order multi-index (last axis fastest).
            for k in (0..ndim).rev() {
                index[k] += 1;
                if index[k] < self.shape[k] {
                    break;
                }
                index[k] = 0;
            }
        }
        out
    }
}

/// A numpy array of dtype `object` (`'O'`): its shape and its elements, already decoded, in C
/// order (`items.len()` is the product of `shape`, 1 for a 0-d array). The elements are any
/// [`Value`]: dicts, numbers, strings, numeric arrays, other object arrays, ...
///
/// numpy pickles an object array as the list of its elements in C order whatever its memory
/// layout, so a Fortran-ordered object array reads like any other.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectArray {
    pub shape: Vec<usize>,
    pub items: Vec<Value>,
}

impl ObjectArray {
    /// The single element of a 0-d or one-element array, as numpy's `.item()`; `None` when the
    /// array holds zero or several elements (or a caller edited `items` to that effect).
    pub fn item(&self) -> Option<&Value> {
        match self.items.as_slice() {
            [only] => Some(only),
            _ => None,
        }
    }
}

/// Decodes fixed-size elements, swapping bytes first for big-endian data; `f` reads little-endian.
fn decode<const N: usize, T>(data: &[u8], big_endian: bool, f: impl Fn([u8; N]) -> T) -> Vec<T> {
    data.chunks_exact(N)
        .map(|chunk| {
            let mut b: [u8; N] = chunk.try_into().expect("chunks_exact yields N bytes");
            if big_endian {
                b.reverse();
            }
            f(b)
        })
        .collect()
}

/// IEEE binary16 to f64 (exact).
fn f16_to_f64(bits: u16) -> f64 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((bits >> 10) & 0x1f);
    let frac = f64::from(bits & 0x3ff);
    match exp {
        0 => sign * frac * 2f64.powi(-24),
        31 if frac == 0.0 => sign * f64::INFINITY,
        31 => f64::NAN,
        _ => sign * (1.0 + frac / 1024.0) * 2f64.powi(exp - 15),
    }
}
