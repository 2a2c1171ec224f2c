//! What `REDUCE`, `NEWOBJ` and `BUILD` do on each allowed global: code here builds the plain
//! data that numpy's, scipy's and chumpy's own `__reduce__` / `__setstate__` would rebuild,
//! validating every size against the bytes present. One file per library:
//!
//! * [`numpy`]: `ndarray` (`_reconstruct` + `BUILD`, `_frombuffer`), object arrays (dtype
//!   `'O'`, `_reconstruct` + `BUILD` with a list of elements), `dtype`, numpy scalars;
//! * [`scipy`]: `csc_matrix` / `csr_matrix` (and the `_array` classes) from their state dict;
//! * [`chumpy`]: `Ch`, which becomes the array in its `x`;
//! * [`builtins`]: `set` / `frozenset` and `_codecs.encode` (how Python 3 writes `bytes` in
//!   protocol 2).
//!
//! `copyreg._reconstructor`, the protocol-0/1 form of `NEWOBJ`, is pickle's own mechanism and
//! lives with the other object opcodes in the machine.

mod builtins;
mod chumpy;
mod numpy;
mod scipy;
