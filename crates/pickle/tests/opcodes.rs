//! The pickle reader, opcode family by opcode family, on tiny pickles written by CPython 3.11
//! (`pickle.dumps(..., protocol=N)`, bytes pasted verbatim; the Python expression is above each
//! constant, with stub `chumpy.ch.Ch` / `scipy.sparse._csr.csr_matrix` classes whose instance
//! dicts mirror the real ones), and on hand-made malformed or hostile pickles that must give a
//! specific error.

use pickle::{parse, PickleError, ScalarKind, SparseCsc, Value};

fn s(text: &str) -> Value {
    Value::Str(text.to_owned())
}

fn array(value: &Value) -> &pickle::NdArray {
    match value {
        Value::Array(a) => a,
        other => panic!("expected an ndarray, found {}", other.type_name()),
    }
}

fn list(value: Value) -> Vec<Value> {
    match value {
        Value::List(items) => items,
        other => panic!("expected a list, found {}", other.type_name()),
    }
}

/// Replaces the single occurrence of `from` in `bytes`.
fn patch(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let at = bytes
        .windows(from.len())
        .position(|w| w == from)
        .expect("pattern present");
    assert!(
        bytes[at + 1..].windows(from.len()).all(|w| w != from),
        "pattern is unique"
    );
    [&bytes[..at], to, &bytes[at + from.len()..]].concat()
}

/// `pickle.dumps(P0_SCALARS, protocol=0)`
const P0_SCALARS: &[u8] = b"(lp0\nNaI01\naI00\naI7\naI-5\naL1099511627776L\naF1.5\naVcaf\xe9\np1\nac_codecs\nencode\np2\n(Vby\np3\nVlatin1\np4\ntp5\nRp6\na.";
/// `pickle.dumps(P0_CONTAINERS, protocol=0)`
const P0_CONTAINERS: &[u8] = b"(dp0\nVt\np1\n(I1\nI2\ntp2\nsVl\np3\n(lp4\nI3\nasVe\np5\n(ts.";
/// `pickle.dumps(P1_CONTAINERS, protocol=1)`
const P1_CONTAINERS: &[u8] = b"}q\x00(X\x01\x00\x00\x00tq\x01(K\x01G@\x04\x00\x00\x00\x00\x00\x00X\x01\x00\x00\x00xq\x02tq\x03X\x01\x00\x00\x00lq\x04]q\x05(K\x01M,\x01Jp\x11\x01\x00J\xff\xff\xff\xffeX\x01\x00\x00\x00nq\x06Nu.";
/// `pickle.dumps(P2_TUPLES_LONG, protocol=2)`
const P2_TUPLES_LONG: &[u8] = b"\x80\x02]q\x00()K\x01\x85q\x01K\x01K\x02\x86q\x02K\x01K\x02K\x03\x87q\x03(K\x01K\x02K\x03K\x04tq\x04\x88\x89\x8a\x06\x00\x00\x00\x00\x00\x01\x8a\x08\x00\x00\x00\x00\x00\x00\x00\x80\x8a\x08\xff\xff\xff\xff\xff\xff\xff\x7fe.";
/// `pickle.dumps(P3_BYTES, protocol=3)`
const P3_BYTES: &[u8] = b"\x80\x03]q\x00(C\x02abq\x01B,\x01\x00\x00xxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxxq\x02e.";
/// `pickle.dumps(P4_SETS, protocol=4)`
const P4_SETS: &[u8] = b"\x80\x04\x95\x16\x00\x00\x00\x00\x00\x00\x00]\x94(\x8f\x94(K\x01K\x02\x90(K\x03\x91\x94\x8c\x01k\x94e.";
/// `pickle.dumps(P5_BYTEARRAY, protocol=5)`
const P5_BYTEARRAY: &[u8] =
    b"\x80\x05\x95\x0e\x00\x00\x00\x00\x00\x00\x00\x96\x03\x00\x00\x00\x00\x00\x00\x00xyz\x94.";
/// `pickle.dumps(SHARED, protocol=2)`
const SHARED: &[u8] = b"\x80\x02]q\x00(]q\x01(K\x01K\x02eh\x01e.";
/// `pickle.dumps(NP_P2, protocol=2)`
const NP_P2: &[u8] = b"\x80\x02cnumpy._core.multiarray\n_reconstruct\nq\x00cnumpy\nndarray\nq\x01K\x00\x85q\x02c_codecs\nencode\nq\x03X\x01\x00\x00\x00bq\x04X\x06\x00\x00\x00latin1q\x05\x86q\x06Rq\x07\x87q\x08Rq\x09(K\x01K\x02K\x03\x86q\ncnumpy\ndtype\nq\x0bX\x02\x00\x00\x00f8q\x0c\x89\x88\x87q\x0dRq\x0e(K\x03X\x01\x00\x00\x00<q\x0fNNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tq\x10b\x89h\x03X1\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\xc3\xb0?\x00\x00\x00\x00\x00\x00\x00@\x00\x00\x00\x00\x00\x00\x08@\x00\x00\x00\x00\x00\x00\x10@\x00\x00\x00\x00\x00\x00\x14@q\x11h\x05\x86q\x12Rq\x13tq\x14b.";
/// `pickle.dumps(NP_P4_FORTRAN_I16, protocol=4)`
const NP_P4_FORTRAN_I16: &[u8] = b"\x80\x04\x95\x97\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x02K\x03\x86\x94h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02i2\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x88C\x0c\x00\x00\x03\x00\x01\x00\x04\x00\x02\x00\x05\x00\x94t\x94b.";
/// `pickle.dumps(NP_P4_BIG_ENDIAN, protocol=4)`
const NP_P4_BIG_ENDIAN: &[u8] = b"\x80\x04\x95\x95\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x03\x85\x94h\x03\x8c\x05dtype\x94\x93\x94\x8c\x02i4\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01>\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x0c\x00\x00\x00\x01\xff\xff\xff\xfe\x00\x00\x00\x03\x94t\x94b.";
/// `pickle.dumps(NP_P4_KINDS, protocol=4)`
const NP_P4_KINDS: &[u8] = b"\x80\x04\x95#\x02\x00\x00\x00\x00\x00\x00]\x94(\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x02\x85\x94h\x04\x8c\x05dtype\x94\x93\x94\x8c\x02b1\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01|\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x02\x01\x00\x94t\x94bh\x03h\x06K\x00\x85\x94h\x08\x87\x94R\x94(K\x01K\x01\x85\x94h\x0d\x8c\x02i1\x94\x89\x88\x87\x94R\x94(K\x03h\x11NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x01\xff\x94t\x94bh\x03h\x06K\x00\x85\x94h\x08\x87\x94R\x94(K\x01K\x01\x85\x94h\x0d\x8c\x02u1\x94\x89\x88\x87\x94R\x94(K\x03h\x11NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89h\x1dt\x94bh\x03h\x06K\x00\x85\x94h\x08\x87\x94R\x94(K\x01K\x01\x85\x94h\x0d\x8c\x02f4\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x04\x00\x00\x00?\x94t\x94bh\x03h\x06K\x00\x85\x94h\x08\x87\x94R\x94(K\x01K\x01\x85\x94h\x0d\x8c\x02u2\x94\x89\x88\x87\x94R\x94(K\x03h/NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x02\xff\xff\x94t\x94bh\x03h\x06K\x00\x85\x94h\x08\x87\x94R\x94(K\x01K\x01\x85\x94h\x0d\x8c\x02u8\x94\x89\x88\x87\x94R\x94(K\x03h/NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x08\x00\x00\x00\x00\x00\x00\x00\x80\x94t\x94bh\x03h\x06K\x00\x85\x94h\x08\x87\x94R\x94(K\x01K\x02\x85\x94h\x0d\x8c\x02f2\x94\x89\x88\x87\x94R\x94(K\x03h/NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x04\x00>\x00\xc0\x94t\x94be.";
/// `pickle.dumps(NP_P5, protocol=5)`
const NP_P5: &[u8] = b"\x80\x05\x95\x96\x00\x00\x00\x00\x00\x00\x00\x8c\x13numpy._core.numeric\x94\x8c\x0b_frombuffer\x94\x93\x94(\x96 \x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\xf0?\x00\x00\x00\x00\x00\x00\x00@\x00\x00\x00\x00\x00\x00\x08@\x00\x00\x00\x00\x00\x00\x10@\x94\x8c\x05numpy\x94\x8c\x05dtype\x94\x93\x94\x8c\x02f8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94bK\x02K\x02\x86\x94\x8c\x01C\x94t\x94R\x94.";
/// `pickle.dumps(NP_SCALAR, protocol=4)`
const NP_SCALAR: &[u8] = b"\x80\x04\x95j\x00\x00\x00\x00\x00\x00\x00\x8c\x16numpy._core.multiarray\x94\x8c\x06scalar\x94\x93\x94\x8c\x05numpy\x94\x8c\x05dtype\x94\x93\x94\x8c\x02f8\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94bC\x08\x00\x00\x00\x00\x00\x00\x0c@\x94\x86\x94R\x94.";
/// `pickle.dumps(CH_P1, protocol=1)`
const CH_P1: &[u8] = b"ccopy_reg\n_reconstructor\nq\x00(cchumpy.ch\nCh\nq\x01c__builtin__\nobject\nq\x02Ntq\x03Rq\x04}q\x05(X\x01\x00\x00\x00xq\x06cnumpy._core.multiarray\n_reconstruct\nq\x07(cnumpy\nndarray\nq\x08(K\x00tq\x09c_codecs\nencode\nq\n(X\x01\x00\x00\x00bq\x0bX\x06\x00\x00\x00latin1q\x0ctq\x0dRq\x0etq\x0fRq\x10(K\x01(K\x02tq\x11cnumpy\ndtype\nq\x12(X\x02\x00\x00\x00f8q\x13I00\nI01\ntq\x14Rq\x15(K\x03X\x01\x00\x00\x00<q\x16NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tq\x17bI00\nh\n(X\x11\x00\x00\x00\x00\x00\x00\x00\x00\x00\xc3\xb0?\x00\x00\x00\x00\x00\x00\x00@q\x18h\x0ctq\x19Rq\x1atq\x1bbX\x0b\x00\x00\x00_dirty_varsq\x1cc__builtin__\nset\nq\x1d(]q\x1eh\x06atq\x1fRq ub.";
/// `pickle.dumps(CSR_P4, protocol=4)`
const CSR_P4: &[u8] = b"\x80\x04\x95\x87\x01\x00\x00\x00\x00\x00\x00\x8c\x11scipy.sparse._csr\x94\x8c\ncsr_matrix\x94\x93\x94)\x81\x94}\x94(\x8c\x06_shape\x94K\x02K\x03\x86\x94\x8c\x06format\x94\x8c\x03csr\x94\x8c\x08maxprint\x94K2\x8c\x06indptr\x94\x8c\x16numpy._core.multiarray\x94\x8c\x0c_reconstruct\x94\x93\x94\x8c\x05numpy\x94\x8c\x07ndarray\x94\x93\x94K\x00\x85\x94C\x01b\x94\x87\x94R\x94(K\x01K\x03\x85\x94h\x0e\x8c\x05dtype\x94\x93\x94\x8c\x02i4\x94\x89\x88\x87\x94R\x94(K\x03\x8c\x01<\x94NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x0c\x00\x00\x00\x00\x02\x00\x00\x00\x03\x00\x00\x00\x94t\x94b\x8c\x07indices\x94h\x0dh\x10K\x00\x85\x94h\x12\x87\x94R\x94(K\x01K\x03\x85\x94h\x1a\x89C\x0c\x00\x00\x00\x00\x02\x00\x00\x00\x01\x00\x00\x00\x94t\x94b\x8c\x04data\x94h\x0dh\x10K\x00\x85\x94h\x12\x87\x94R\x94(K\x01K\x03\x85\x94h\x17\x8c\x02f8\x94\x89\x88\x87\x94R\x94(K\x03h\x1bNNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00t\x94b\x89C\x18\x00\x00\x00\x00\x00\x00\xf8?\x00\x00\x00\x00\x00\x00\x00\xc0\x00\x00\x00\x00\x00\x00\x10@\x94t\x94bub.";
/// `pickle.dumps(OS_SYSTEM, protocol=0)`
const OS_SYSTEM: &[u8] = b"cposix\nsystem\np0\n.";
/// `pickle.dumps(EVAL, protocol=4)`
const EVAL: &[u8] =
    b"\x80\x04\x95\x15\x00\x00\x00\x00\x00\x00\x00\x8c\x08builtins\x94\x8c\x04eval\x94\x93\x94.";

#[test]
fn protocol_0_text_opcodes() {
    // INT (including the I01/I00 booleans), LONG, FLOAT, UNICODE (raw-unicode-escape, latin-1
    // byte for é), PUT, LIST/APPEND, and `bytes` through `_codecs.encode`.
    let expected = Value::List(vec![
        Value::None,
        Value::Bool(true),
        Value::Bool(false),
        Value::Int(7),
        Value::Int(-5),
        Value::Int(1 << 40),
        Value::Float(1.5),
        s("café"),
        Value::Bytes(b"by".to_vec()),
    ]);
    assert_eq!(parse(P0_SCALARS), Ok(expected));
    // DICT/SETITEM, TUPLE from a mark, and the empty tuple.
    let expected = Value::Dict(vec![
        (s("t"), Value::Tuple(vec![Value::Int(1), Value::Int(2)])),
        (s("l"), Value::List(vec![Value::Int(3)])),
        (s("e"), Value::Tuple(vec![])),
    ]);
    assert_eq!(parse(P0_CONTAINERS), Ok(expected));
    // STRING is a Python 2 str, read as latin-1 (escapes decoded).
    assert_eq!(parse(b"S'ab\\x00c'\np0\n."), Ok(s("ab\0c")));
}

#[test]
fn protocol_1_binary_opcodes() {
    // BININT1/BININT2/BININT, BINFLOAT, BINUNICODE, EMPTY_DICT/EMPTY_LIST, APPENDS, SETITEMS,
    // BINPUT, NONE.
    let expected = Value::Dict(vec![
        (
            s("t"),
            Value::Tuple(vec![Value::Int(1), Value::Float(2.5), s("x")]),
        ),
        (
            s("l"),
            Value::List(vec![
                Value::Int(1),
                Value::Int(300),
                Value::Int(70000),
                Value::Int(-1),
            ]),
        ),
        (s("n"), Value::None),
    ]);
    assert_eq!(parse(P1_CONTAINERS), Ok(expected));
    // SHORT_BINSTRING is a Python 2 str: latin-1 text.
    assert_eq!(parse(b"U\x04caf\xe9."), Ok(s("café")));
}

#[test]
fn protocol_2_tuples_booleans_and_longs() {
    let int = Value::Int;
    let expected = Value::List(vec![
        Value::Tuple(vec![]),
        Value::Tuple(vec![int(1)]),
        Value::Tuple(vec![int(1), int(2)]),
        Value::Tuple(vec![int(1), int(2), int(3)]),
        Value::Tuple(vec![int(1), int(2), int(3), int(4)]),
        Value::Bool(true),
        Value::Bool(false),
        int(1 << 40),
        int(i64::MIN),
        int(i64::MAX),
    ]);
    assert_eq!(parse(P2_TUPLES_LONG), Ok(expected));
}

#[test]
fn protocol_3_to_5_bytes_sets_frames() {
    assert_eq!(
        parse(P3_BYTES),
        Ok(Value::List(vec![
            Value::Bytes(b"ab".to_vec()),
            Value::Bytes(vec![b'x'; 300])
        ]))
    );
    // FRAME, MEMOIZE, EMPTY_SET/ADDITEMS, FROZENSET, SHORT_BINUNICODE.
    let expected = Value::List(vec![
        Value::Set(vec![Value::Int(1), Value::Int(2)]),
        Value::Set(vec![Value::Int(3)]),
        s("k"),
    ]);
    assert_eq!(parse(P4_SETS), Ok(expected));
    assert_eq!(parse(P5_BYTEARRAY), Ok(Value::Bytes(b"xyz".to_vec())));
    // BINBYTES8 and BINUNICODE8 (CPython only writes them above 4 GiB, so built by hand).
    assert_eq!(
        parse(b"\x8e\x02\x00\x00\x00\x00\x00\x00\x00hi."),
        Ok(Value::Bytes(b"hi".to_vec()))
    );
    assert_eq!(
        parse(b"\x8d\x02\x00\x00\x00\x00\x00\x00\x00hi."),
        Ok(s("hi"))
    );
}

#[test]
fn memo_references_and_stack_opcodes() {
    // BINGET of a memoised list gives the same contents twice.
    let inner = Value::List(vec![Value::Int(1), Value::Int(2)]);
    assert_eq!(parse(SHARED), Ok(Value::List(vec![inner.clone(), inner])));
    // LONG_BINPUT/LONG_BINGET, GET, DUP, POP, POP_MARK.
    assert_eq!(
        parse(b"K\x07r\x00\x01\x00\x000j\x00\x01\x00\x00."),
        Ok(Value::Int(7))
    );
    assert_eq!(parse(b"K\x08p3\n0g3\n."), Ok(Value::Int(8)));
    assert_eq!(
        parse(b"K\x092\x86."),
        Ok(Value::Tuple(vec![Value::Int(9), Value::Int(9)]))
    );
    assert_eq!(parse(b"N(K\x01K\x021."), Ok(Value::None));
    // POP on an empty frame drops the mark, as Python 3 does.
    assert_eq!(parse(b"N(0."), Ok(Value::None));
    // A dict key set twice: `get` returns the later value, like Python's dict.
    let dup = parse(b"}(X\x01\x00\x00\x00aK\x01X\x01\x00\x00\x00aK\x02u.").unwrap();
    assert_eq!(dup.get("a"), Some(&Value::Int(2)));
    // Bytes keys (encoding='bytes' style) are found by `get` too.
    assert_eq!(
        parse(b"\x80\x03}q\x00C\x01kq\x01K\x01s.").unwrap().get("k"),
        Some(&Value::Int(1))
    );
}

#[test]
fn numpy_arrays_in_every_protocol() {
    // Protocol 2 from Python 3: the payload is `_codecs.encode(str, 'latin1')`.
    let a = parse(NP_P2).unwrap();
    assert_eq!(array(&a).shape, [2, 3]);
    assert_eq!(array(&a).to_f64(), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    // Fortran order comes back in C order.
    let a = parse(NP_P4_FORTRAN_I16).unwrap();
    assert!(array(&a).is_fortran_order());
    assert_eq!(array(&a).dtype.kind, ScalarKind::I16);
    assert_eq!(array(&a).to_i64(), Ok(vec![0, 1, 2, 3, 4, 5]));
    assert_eq!(array(&a).to_f64(), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    // Big-endian payload.
    let a = parse(NP_P4_BIG_ENDIAN).unwrap();
    assert!(array(&a).dtype.big_endian);
    assert_eq!(array(&a).to_i64(), Ok(vec![1, -2, 3]));
    assert_eq!(array(&a).dtype.to_string(), ">i4");
    // Protocol 5: `_frombuffer` over an in-band BYTEARRAY8.
    let a = parse(NP_P5).unwrap();
    assert_eq!(array(&a).shape, [2, 2]);
    assert_eq!(array(&a).to_f64(), [1.0, 2.0, 3.0, 4.0]);
    // numpy scalars become 0-d arrays.
    let a = parse(NP_SCALAR).unwrap();
    assert!(array(&a).shape.is_empty());
    assert_eq!(array(&a).len(), 1);
    assert_eq!(array(&a).to_f64(), [3.5]);
}

#[test]
fn numpy_element_kinds() {
    let items = list(parse(NP_P4_KINDS).unwrap());
    let kinds: Vec<ScalarKind> = items.iter().map(|v| array(v).dtype.kind).collect();
    use ScalarKind::*;
    assert_eq!(kinds, [Bool, I8, U8, F32, U16, U64, F16]);
    assert_eq!(array(&items[0]).to_i64(), Ok(vec![1, 0]));
    assert_eq!(array(&items[1]).to_i64(), Ok(vec![-1]));
    assert_eq!(array(&items[2]).to_f64(), [255.0]);
    assert_eq!(array(&items[3]).to_f64(), [0.5]);
    assert_eq!(array(&items[4]).to_i64(), Ok(vec![65535]));
    // 2^63 is a valid uint64 but not an i64.
    assert!(matches!(
        array(&items[5]).to_i64(),
        Err(PickleError::IntegerOverflow { .. })
    ));
    assert_eq!(array(&items[5]).to_f64(), [9_223_372_036_854_775_808.0]);
    assert_eq!(array(&items[6]).to_f64(), [1.5, -2.0]);
}

#[test]
fn chumpy_through_copyreg_reconstructor() {
    // Protocol 1 pickles plain classes with copy_reg._reconstructor(cls, object, None).
    let a = parse(CH_P1).unwrap();
    assert_eq!(array(&a).to_f64(), [1.0, 2.0]);
}

#[test]
fn csr_matrix_becomes_csc() {
    // [[1.5, 0, -2], [0, 4, 0]] in CSR.
    let Ok(Value::Sparse(m)) = parse(CSR_P4) else {
        panic!("csr pickle did not give a sparse matrix")
    };
    let expected = SparseCsc {
        shape: (2, 3),
        indptr: vec![0, 1, 2, 3],
        indices: vec![0, 1, 0],
        data: vec![1.5, 4.0, -2.0],
    };
    assert_eq!(m, expected);
    assert_eq!(m.to_dense_row_major(), [1.5, 0.0, -2.0, 0.0, 4.0, 0.0]);
}

fn disallowed(bytes: &[u8]) -> (usize, String, String) {
    match parse(bytes) {
        Err(PickleError::DisallowedGlobal {
            offset,
            module,
            name,
        }) => (offset, module, name),
        other => panic!("expected a disallowed global, found {other:?}"),
    }
}

#[test]
fn globals_outside_the_allow_list_are_rejected_by_name() {
    assert_eq!(disallowed(OS_SYSTEM), (0, "posix".into(), "system".into()));
    assert_eq!(disallowed(EVAL), (29, "builtins".into(), "eval".into()));
    // The textbook exploit, `os.system('echo hi')`.
    assert_eq!(
        disallowed(b"cos\nsystem\n(S'echo hi'\ntR."),
        (0, "os".into(), "system".into())
    );
    assert_eq!(
        disallowed(b"c__builtin__\neval\n(S'1'\ntR."),
        (0, "__builtin__".into(), "eval".into())
    );
    assert_eq!(
        disallowed(b"\x80\x02csubprocess\nPopen\n."),
        (2, "subprocess".into(), "Popen".into())
    );
    // A near miss of an allowed name.
    assert_eq!(
        disallowed(b"cnumpy\nload\n."),
        (0, "numpy".into(), "load".into())
    );
    let message = parse(OS_SYSTEM).unwrap_err().to_string();
    assert_eq!(
        message,
        "global posix.system at offset 0 is not on the allow-list"
    );
    // Allowed globals cannot be called in ways their pickles never use.
    assert!(matches!(
        parse(b"cchumpy.ch\nCh\n)R."),
        Err(PickleError::BadCall { offset: 15, .. })
    ));
    // A bare global is not data.
    assert!(matches!(
        parse(b"cnumpy\ndtype\n."),
        Err(PickleError::UnsupportedValue { offset: 0, .. })
    ));
}

#[test]
fn malformed_opcodes_give_structured_errors() {
    use PickleError::*;
    assert_eq!(
        parse(b"\x80\x02\xff."),
        Err(UnknownOpcode {
            offset: 2,
            opcode: 0xff
        })
    );
    assert_eq!(
        parse(b"Pfoo\n."),
        Err(UnsupportedOpcode {
            offset: 0,
            name: "PERSID"
        })
    );
    assert_eq!(
        parse(b"\x80\x02\x82\x01."),
        Err(UnsupportedOpcode {
            offset: 2,
            name: "EXT1"
        })
    );
    assert_eq!(
        parse(b"\x80\x06N."),
        Err(UnsupportedProtocol {
            offset: 0,
            protocol: 6
        })
    );
    assert_eq!(
        parse(b"N"),
        Err(Truncated {
            offset: 1,
            what: "STOP",
            needed: 1,
            available: 0
        })
    );
    assert_eq!(
        parse(b"h\x05."),
        Err(MissingMemo {
            offset: 0,
            opcode: "BINGET",
            key: 5
        })
    );
    assert_eq!(
        parse(b"a."),
        Err(StackUnderflow {
            offset: 0,
            opcode: "APPEND"
        })
    );
    // Items below a mark belong to the enclosing frame (Python: "unexpected MARK found").
    assert_eq!(
        parse(b"N(a."),
        Err(StackUnderflow {
            offset: 2,
            opcode: "APPEND"
        })
    );
    assert_eq!(
        parse(b"t."),
        Err(MissingMark {
            offset: 0,
            opcode: "TUPLE"
        })
    );
    assert!(matches!(
        parse(b"K\x01K\x02a."),
        Err(TypeMismatch {
            offset: 4,
            opcode: "APPEND",
            expected: "list",
            found: "int"
        })
    ));
    assert!(matches!(
        parse(b"T\xff\xff\xff\xff."),
        Err(BadArgument {
            offset: 0,
            opcode: "BINSTRING",
            ..
        })
    ));
    // pickle.dumps(2**64, protocol=2): does not fit in i64.
    assert!(matches!(
        parse(b"\x80\x02\x8a\t\x00\x00\x00\x00\x00\x00\x00\x00\x01."),
        Err(IntegerOverflow { .. })
    ));
    assert!(matches!(
        parse(b"I99999999999999999999\n."),
        Err(IntegerOverflow { .. })
    ));
}

#[test]
fn declared_lengths_are_checked_before_allocating() {
    use PickleError::*;
    // 4 GiB string, 2 bytes present.
    assert_eq!(
        parse(b"X\xff\xff\xff\xffab"),
        Err(Truncated {
            offset: 5,
            what: "BINUNICODE",
            needed: 0xffff_ffff,
            available: 2
        })
    );
    assert_eq!(
        parse(b"\x8e\xff\xff\xff\xff\xff\xff\xff\xff."),
        Err(Truncated {
            offset: 9,
            what: "BINBYTES8",
            needed: u64::MAX,
            available: 1
        })
    );
    assert!(matches!(
        parse(b"\x80\x04\x95\x00\x00\x00\x00\x00\x00\x00\x10N."),
        Err(Truncated { what: "FRAME", .. })
    ));
    // An array whose shape product overflows.
    let huge = patch(
        NP_P4_BIG_ENDIAN,
        b"(K\x01K\x03\x85",
        b"(K\x01\x8a\x08\xff\xff\xff\xff\xff\xff\xff\x7f\x85",
    );
    match parse(&huge) {
        Err(BadArray { detail, .. }) => assert!(detail.contains("overflows"), "{detail}"),
        other => panic!("expected an overflow error, found {other:?}"),
    }
    // An array whose shape asks for more bytes than the payload has.
    let long = patch(NP_P4_BIG_ENDIAN, b"(K\x01K\x03\x85", b"(K\x01K\x04\x85");
    match parse(&long) {
        Err(BadArray { detail, .. }) => {
            assert_eq!(detail, "shape [4] of >i4 needs 16 bytes, payload has 12")
        }
        other => panic!("expected a size mismatch, found {other:?}"),
    }
    // dtypes that are neither numeric nor object (here 'U8', fixed-width text) are refused;
    // object arrays ('O') are tested in tests/object_arrays.rs.
    assert!(matches!(
        parse(b"cnumpy\ndtype\n(VU8\nI00\nI01\ntR."),
        Err(UnsupportedDType { .. })
    ));
}

#[test]
fn sparse_matrices_are_validated() {
    // Column 9 does not exist in a 2 x 3 matrix.
    let bad_index = patch(
        CSR_P4,
        b"\x00\x00\x00\x00\x02\x00\x00\x00\x01\x00\x00\x00",
        b"\x00\x00\x00\x00\x09\x00\x00\x00\x01\x00\x00\x00",
    );
    match parse(&bad_index) {
        Err(PickleError::BadSparse { detail, .. }) => {
            assert!(detail.contains("index 9"), "{detail}")
        }
        other => panic!("expected a sparse error, found {other:?}"),
    }
    // indptr that decreases.
    let bad_ptr = patch(
        CSR_P4,
        b"\x00\x00\x00\x00\x02\x00\x00\x00\x03\x00\x00\x00",
        b"\x00\x00\x00\x00\x04\x00\x00\x00\x03\x00\x00\x00",
    );
    assert!(matches!(
        parse(&bad_ptr),
        Err(PickleError::BadSparse { .. })
    ));
}

#[test]
fn self_reference_and_sharing_blowup_are_bounded() {
    // l = []; l.append(l): Python prints [[...]]; as a tree it never ends.
    assert!(matches!(
        parse(b"]q\x00h\x00a."),
        Err(PickleError::TooDeep { .. })
    ));
    // "Billion laughs": each list holds the previous one twice, 2^40 leaves from ~300 bytes.
    let mut bytes = b"]q\x00".to_vec();
    for i in 1u8..=40 {
        bytes.extend_from_slice(&[b'(', b'h', i - 1, b'h', i - 1, b'l', b'q', i]);
    }
    bytes.push(b'.');
    assert!(matches!(parse(&bytes), Err(PickleError::OverBudget { .. })));
    // A long run of one-byte pushes cannot grow the stack beyond the budget either.
    let mut nones = vec![b'N'; 3 << 20];
    nones.push(b'.');
    assert!(matches!(parse(&nones), Err(PickleError::OverBudget { .. })));
}
