//! Writing pickles: [`to_bytes`] encodes a [`Value`] tree as a protocol-4 pickle that
//! Python's `pickle.load` reads back as the same data, numpy arrays included (as
//! `numpy.core.multiarray._reconstruct` + `BUILD`, the form `ndarray.__reduce__` produces,
//! which numpy 1 and 2 both load; object arrays carry their elements as a list). No memo
//! and no framing are written (both are optional in protocol 4).

use crate::ndarray::{NdArray, ObjectArray};
use crate::value::Value;

/// Why a value cannot be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WriteError {
    /// The value has no pickle form here (scipy sparse matrices are read-only).
    #[error("cannot write {0} values")]
    Unsupported(&'static str),
}

/// The protocol-4 pickle of `value`.
///
/// # Errors
/// [`WriteError::Unsupported`] for a scipy sparse matrix anywhere in the tree.
pub fn to_bytes(value: &Value) -> Result<Vec<u8>, WriteError> {
    let mut out = vec![0x80, 4];
    write(value, &mut out)?;
    out.push(b'.');
    Ok(out)
}

fn text(s: &str, out: &mut Vec<u8>) {
    let b = s.as_bytes();
    if b.len() < 256 {
        out.push(0x8c);
        out.push(b.len() as u8);
    } else {
        out.push(b'X');
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(b);
}

fn bytes(b: &[u8], out: &mut Vec<u8>) {
    if b.len() < 256 {
        out.push(b'C');
        out.push(b.len() as u8);
    } else if let Ok(n) = u32::try_from(b.len()) {
        out.push(b'B');
        out.extend_from_slice(&n.to_le_bytes());
    } else {
        out.push(0x8e);
        out.extend_from_slice(&(b.len() as u64).to_le_bytes());
    }
    out.extend_from_slice(b);
}

fn int(i: i64, out: &mut Vec<u8>) {
    if (0..256).contains(&i) {
        out.extend_from_slice(&[b'K', i as u8]);
    } else if let Ok(v) = i32::try_from(i) {
        out.push(b'J');
        out.extend_from_slice(&v.to_le_bytes());
    } else {
        // LONG1: little-endian two's complement, 8 bytes.
        out.extend_from_slice(&[0x8a, 8]);
        out.extend_from_slice(&i.to_le_bytes());
    }
}

fn global(module: &str, name: &str, out: &mut Vec<u8>) {
    text(module, out);
    text(name, out);
    out.push(0x93);
}

/// `numpy.dtype(code, False, True)` with its `BUILD` state `(3, order, None, None, None, -1,
/// -1, flags)`, as `dtype.__reduce__` gives it.
fn dtype(code: &str, order: &str, flags: i64, out: &mut Vec<u8>) {
    global("numpy", "dtype", out);
    text(code, out);
    out.extend_from_slice(&[0x89, 0x88, 0x87, b'R']);
    out.push(b'(');
    int(3, out);
    text(order, out);
    out.extend_from_slice(b"NNN");
    int(-1, out);
    int(-1, out);
    int(flags, out);
    out.extend_from_slice(b"tb");
}

/// `_reconstruct(ndarray, (0,), b'b')` then `BUILD (1, shape, dtype, False, payload)`.
fn array_header(shape: &[usize], out: &mut Vec<u8>) {
    global("numpy.core.multiarray", "_reconstruct", out);
    global("numpy", "ndarray", out);
    int(0, out);
    out.push(0x85);
    bytes(b"b", out);
    out.extend_from_slice(&[0x87, b'R']);
    out.push(b'(');
    int(1, out);
    out.push(b'(');
    for &d in shape {
        int(d as i64, out);
    }
    out.push(b't');
}

fn ndarray(a: &NdArray, out: &mut Vec<u8>) {
    array_header(&a.shape, out);
    let code = a.dtype.kind.code();
    let order = if a.dtype.kind.size() == 1 { "|" } else { "<" };
    dtype(code, order, 0, out);
    out.push(0x89);
    bytes(&a.c_order_le_bytes(), out);
    out.extend_from_slice(b"tb");
}

fn object_array(a: &ObjectArray, out: &mut Vec<u8>) -> Result<(), WriteError> {
    array_header(&a.shape, out);
    dtype("O8", "|", 63, out);
    out.push(0x89);
    container(Some(b']'), &a.items, b'e', out)?;
    out.extend_from_slice(b"tb");
    Ok(())
}

/// `open` (an empty container, or nothing for a tuple), then `MARK items close`; an empty
/// list, dict or set needs no MARK.
fn container(open: Option<u8>, items: &[Value], close: u8, out: &mut Vec<u8>) -> Result<(), WriteError> {
    if let Some(op) = open {
        out.push(op);
        if items.is_empty() {
            return Ok(());
        }
    }
    out.push(b'(');
    for v in items {
        write(v, out)?;
    }
    out.push(close);
    Ok(())
}

fn write(value: &Value, out: &mut Vec<u8>) -> Result<(), WriteError> {
    match value {
        Value::None => out.push(b'N'),
        Value::Bool(b) => out.push(if *b { 0x88 } else { 0x89 }),
        Value::Int(i) => int(*i, out),
        Value::Float(x) => {
            out.push(b'G');
            out.extend_from_slice(&x.to_be_bytes());
        }
        Value::Str(s) => text(s, out),
        Value::Bytes(b) => bytes(b, out),
        Value::Tuple(items) => container(None, items, b't', out)?,
        Value::List(items) => container(Some(b']'), items, b'e', out)?,
        Value::Dict(pairs) => {
            let flat: Vec<Value> = pairs.iter().flat_map(|(k, v)| [k.clone(), v.clone()]).collect();
            container(Some(b'}'), &flat, b'u', out)?
        }
        Value::Set(items) => container(Some(0x8f), items, 0x90, out)?,
        Value::Array(a) => ndarray(a, out),
        Value::ObjectArray(a) => object_array(a, out)?,
        Value::Sparse(_) => return Err(WriteError::Unsupported("scipy sparse")),
    }
    Ok(())
}
