//! A safe reader for Python pickles of numeric data: the pickles MANO is distributed in, and
//! numpy, scipy and chumpy data in general.
//!
//! The official `MANO_RIGHT.pkl` / `MANO_LEFT.pkl` are Python-2 pickles (protocol 2) holding
//! numpy arrays, a chumpy `Ch` object (`shapedirs`) and a scipy `csc_matrix` (`J_regressor`);
//! the "cleaned" files made with smplx's tools are Python-3 pickles (protocol 4) of plain numpy
//! arrays. HaMeR's training data (`<key>.data.pyd` in its webdataset tars) is a protocol-4
//! pickle of a list of dicts of numpy arrays, with a numpy *object* array in `extra_info`.
//! Loading any of these with Python's `pickle` runs whatever callables the file names, so an
//! untrusted file can run arbitrary code. [`parse`] reads the same files without executing
//! anything.
//!
//! # The subset
//! [`parse`] is a small virtual machine for the opcodes of protocols 0–5 as documented in
//! CPython's `Lib/pickletools.py`: stack and mark handling, the memo, every scalar, string and
//! container opcode, `GLOBAL`/`STACK_GLOBAL`, `REDUCE`, `NEWOBJ`/`NEWOBJ_EX` and `BUILD`. It does
//! not support persistent ids (`PERSID`, `BINPERSID`), the extension registry (`EXT1/2/4`),
//! protocol-0 instantiation (`INST`, `OBJ`) or out-of-band buffers (`NEXT_BUFFER`,
//! `READONLY_BUFFER`); these, like unknown opcodes, are an error naming the opcode and its
//! offset. Integers must fit in an `i64`.
//!
//! # Globals
//! `GLOBAL` never imports anything: the `(module, name)` pair is looked up in a fixed table of
//! the callables that numpy, scipy and chumpy pickles use, and `REDUCE`/`NEWOBJ`/`BUILD` on those
//! are interpreted by code here that builds the equivalent plain data. Any other pair is
//! rejected as [`PickleError::DisallowedGlobal`], naming module and name. The table:
//!
//! | module | name | why |
//! |---|---|---|
//! | `numpy.core.multiarray`, `numpy._core.multiarray` (numpy 2) | `_reconstruct` | `ndarray.__reduce__`, numeric and object arrays |
//! | `numpy` | `ndarray` | class argument of `_reconstruct` |
//! | `numpy` | `dtype` | element type of every array: the numeric kinds of [`ScalarKind`], and `object` (`O`, `O8`, `O4`, with any byte-order prefix) |
//! | `numpy.core.multiarray`, `numpy._core.multiarray` | `scalar` | numpy scalars (become 0-d arrays; numeric dtypes only, numpy has no object scalars) |
//! | `numpy.core.numeric`, `numpy._core.numeric` | `_frombuffer` | `ndarray.__reduce_ex__(5)` |
//! | `scipy.sparse.csc`, `scipy.sparse._csc` | `csc_matrix`, `csc_array` | `J_regressor` |
//! | `scipy.sparse.csr`, `scipy.sparse._csr` | `csr_matrix`, `csr_array` | the same data in row form (converted to CSC) |
//! | `chumpy.ch` | `Ch` | `shapedirs` in the official files; becomes the array in its `x` |
//! | `__builtin__`, `builtins` | `set`, `frozenset` | chumpy's `_dirty_vars` |
//! | `copy_reg`, `copyreg` | `_reconstructor` | protocol 0/1 pickles of the classes above |
//! | `__builtin__`, `builtins` | `object` | base argument of `_reconstructor` |
//! | `_codecs` | `encode` | Python 3 writes `bytes` this way in protocol 2 |
//!
//! # Object arrays
//! numpy pickles an array of dtype `object` (`np.array({'reprojection_loss': 796.2},
//! dtype=object)`, HaMeR's `extra_info['fitting_loss']`) as `_reconstruct` + `BUILD` whose state
//! `(version, shape, dtype('O'), is_fortran, items)` carries the *list* of its elements instead
//! of bytes. [`parse`] returns it as [`Value::ObjectArray`] ([`ObjectArray`]: the shape and the
//! elements in C order; [`ObjectArray::item`] is numpy's `.item()` for a 0-d array). The elements
//! are whatever the rest of the subset can be: `None`, numbers, strings, bytes, containers,
//! numeric arrays, sparse matrices, other object arrays. They are decoded by the same machine,
//! so a callable among them goes through the same allow-list and nothing is executed.
//! * The list must hold exactly the product of the shape elements (checked arithmetic);
//!   anything else is [`PickleError::BadArray`], as is a bytes payload with the object dtype or
//!   a list payload with a numeric one. A tuple payload is refused, as numpy refuses it.
//! * `is_fortran` changes nothing: numpy writes and reads the list in C order whatever the
//!   array's memory layout, so the elements are kept in the order of the list.
//! * The object dtype has no raw-bytes form: `scalar` and `_frombuffer` with it are
//!   [`PickleError::BadCall`].
//!
//! # Why it is safe
//! * Nothing is executed: globals are table entries, not functions.
//! * Every declared length (strings, bytes, frame sizes) is checked against the bytes that
//!   remain before anything is sliced or allocated; array sizes are `shape × itemsize` in checked
//!   arithmetic and must equal the length of the data actually present; memo keys must exist;
//!   sparse matrices are validated (`indptr` monotone with `cols + 1` entries, every row index
//!   in range).
//! * Memory is bounded: the stack, marks, memo, containers (object arrays' elements included)
//!   and the returned tree are charged against a budget of [`BUDGET_PER_INPUT_BYTE`] bytes per
//!   input byte plus [`BUDGET_BASE_BYTES`], so neither deep sharing through the memo ("billion
//!   laughs") nor long runs of one-byte opcodes can grow memory beyond a fixed multiple of the
//!   file size. Array payloads are shared, not copied, between the bytes object and the arrays
//!   that use it.
//! * Nesting is bounded: objects live in a flat arena and are referred to by index, so the
//!   machine itself never recurses; turning the arena into a [`Value`] tree recurses at most
//!   [`MAX_DEPTH`] levels, which also turns self-referencing containers (an object array that
//!   holds itself included) into an error.
//!
//! # Fuzzing
//! This crate depends only on `std` and `thiserror`, so that the cargo-fuzz target in
//! `crates/mano/fuzz` builds it on its own, without the rest of the workspace:
//! `cd crates/mano/fuzz && cargo +nightly fuzz run pickle_parse -- -max_total_time=300`.
//!
//! # Text
//! Python 2 `str` (`STRING`, `BINSTRING`, `SHORT_BINSTRING`) is kept as raw bytes wherever
//! bytes are expected (array payloads) and read as latin-1 wherever text is expected (dict keys,
//! dtype codes, the returned [`Value::Str`]), which is what `pickle.load(f, encoding='latin1')`
//! does.
//!
//! ```
//! use pickle::Value;
//!
//! // pickle.dumps({'a': (1, 2.5)}, protocol=2)
//! let bytes = b"\x80\x02}q\x00X\x01\x00\x00\x00aq\x01K\x01G@\x04\x00\x00\x00\x00\x00\x00\x86q\x02s.";
//! let value = pickle::parse(bytes)?;
//! assert_eq!(value.get("a"), Some(&Value::Tuple(vec![Value::Int(1), Value::Float(2.5)])));
//!
//! // Anything outside the allow-list is refused, naming what the file asked for.
//! let hostile = b"cos\nsystem\n(S'echo hi'\ntR.";
//! let err = pickle::parse(hostile).unwrap_err();
//! assert_eq!(err.to_string(), "global os.system at offset 0 is not on the allow-list");
//! # Ok::<(), pickle::PickleError>(())
//! ```
//!
//! # Modules
//! * [`value`], [`ndarray`], [`sparse`]: the returned data ([`Value`], [`NdArray`] with its
//!   [`DType`] and [`ScalarKind`], [`ObjectArray`], [`SparseCsc`]);
//! * [`error`]: [`PickleError`], naming the offset and opcode at fault;
//! * [`limits`]: [`MAX_DEPTH`] and the memory budget;
//! * `global`: the allow-list above, as roles;
//! * `machine`: the virtual machine, its state and one file per opcode family (stack, memo and
//!   framing; scalars; strings; containers; globals and object construction), and the arena to
//!   tree conversion;
//! * `reconstruct`: what `REDUCE`, `NEWOBJ` and `BUILD` build for numpy, scipy, chumpy and the
//!   builtins, one file each;
//! * `opcode`, `text`: the opcode names, and the latin-1 / protocol-0 text codecs;
//! * [`write`]: the other direction, [`to_bytes`] (a value tree as a protocol-4 pickle that
//!   Python and numpy load), for writing data in the formats that ship as pickles.

pub mod error;
mod global;
pub mod limits;
mod machine;
pub mod ndarray;
mod opcode;
mod reconstruct;
pub mod sparse;
mod text;
pub mod value;
pub mod write;

pub use error::PickleError;
pub use limits::{BUDGET_BASE_BYTES, BUDGET_PER_INPUT_BYTE, MAX_DEPTH};
pub use ndarray::{DType, NdArray, ObjectArray, ScalarKind};
pub use sparse::SparseCsc;
pub use value::Value;
pub use write::{to_bytes, WriteError};

/// Decodes one pickle (Python's `pickle.loads(data, encoding='latin1')`) into plain data,
/// executing nothing. See the crate docs for the accepted subset and the limits.
///
/// # Errors
/// [`PickleError`] for a malformed or truncated stream, an opcode outside the subset, a global
/// not on the allow-list, arguments the reconstructors reject, nesting beyond [`MAX_DEPTH`], or
/// a stream that needs more memory than its budget.
pub fn parse(data: &[u8]) -> Result<Value, PickleError> {
    let mut vm = machine::state::Machine::new(data);
    let top = vm.run()?;
    vm.value_of(top, 0)
}
