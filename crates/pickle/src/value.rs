//! The decoded pickle: [`Value`], a tree of plain data.

use crate::ndarray::{NdArray, ObjectArray};
use crate::sparse::SparseCsc;

/// A decoded pickle: plain data only.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    /// Python 3 `str`, and Python 2 `str` decoded as latin-1.
    Str(String),
    /// `bytes` and `bytearray`.
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    /// Pairs in insertion order. A key set twice appears twice; [`Value::get`] returns the later
    /// value, as Python would.
    Dict(Vec<(Value, Value)>),
    /// `set` and `frozenset`, in pickle order, without deduplication.
    Set(Vec<Value>),
    /// A numpy array, numpy scalar (0-d) or chumpy `Ch` (its `x`).
    Array(NdArray),
    /// A numpy array of dtype `object` (`'O'`), its elements decoded like the rest of the tree.
    ObjectArray(ObjectArray),
    /// A scipy `csc_matrix` / `csc_array` (or a CSR matrix, converted).
    Sparse(SparseCsc),
}

impl Value {
    /// Looks `key` up in a dict whose keys are `str` or `bytes`; `None` for a missing key or a
    /// value that is not a dict.
    pub fn get(&self, key: &str) -> Option<&Value> {
        let Value::Dict(pairs) = self else {
            return None;
        };
        pairs
            .iter()
            .rev()
            .find(|(k, _)| match k {
                Value::Str(s) => s == key,
                Value::Bytes(b) => b.as_slice() == key.as_bytes(),
                _ => false,
            })
            .map(|(_, v)| v)
    }

    /// Python-like name of the variant, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::None => "none",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::Tuple(_) => "tuple",
            Value::List(_) => "list",
            Value::Dict(_) => "dict",
            Value::Set(_) => "set",
            Value::Array(_) => "ndarray",
            Value::ObjectArray(_) => "numpy object array",
            Value::Sparse(_) => "csc_matrix",
        }
    }
}
