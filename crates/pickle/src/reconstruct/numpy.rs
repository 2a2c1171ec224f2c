//! numpy's reconstructors: `ndarray` (`_reconstruct` makes a placeholder that `BUILD` fills
//! from `__setstate__`'s tuple; `_frombuffer` for `__reduce_ex__(5)`), `dtype` (with its byte
//! order from `BUILD`) and numpy scalars (0-d arrays). Every payload must be exactly
//! `shape × itemsize` bytes, computed in checked arithmetic.
//!
//! Arrays of the object dtype (`'O'`) are pickled by numpy as `_reconstruct` + `BUILD` whose
//! payload is the list of the elements in C order (whatever `is_fortran` says: numpy writes
//! and reads that list in C order); the list must hold exactly the product of the shape
//! elements. The elements stay references into the arena, decoded with the rest of the tree.

use std::sync::Arc;

use crate::error::PickleError;
use crate::global::Global;
use crate::machine::state::{ArrayObj, ElemType, Item, Machine, Obj, ObjectArrayObj, Res, ITEM};
use crate::ndarray::{DType, ScalarKind};

impl Machine<'_> {
    /// `_reconstruct(ndarray, shape, typecode)`: a placeholder array that BUILD fills.
    pub(crate) fn reconstruct_ndarray(&mut self, global: Global, args: &[Item]) -> Res<Item> {
        let [cls, _shape, _code] = args[..] else {
            return Err(self.bad_call(
                global,
                format!("expected 3 arguments, found {}", args.len()),
            ));
        };
        if self.global(cls) != Some(Global::NdArrayClass) {
            return Err(self.bad_call(global, "first argument must be numpy.ndarray"));
        }
        let placeholder = ArrayObj {
            shape: vec![0],
            dtype: DType {
                kind: ScalarKind::I8,
                big_endian: false,
            },
            data: Arc::from(Vec::new()),
            fortran_order: false,
        };
        self.alloc(Obj::Array(placeholder), 8)
    }

    /// `dtype(code, align, copy)`: the element kind; BUILD sets the byte order.
    pub(crate) fn new_dtype(&mut self, global: Global, args: &[Item]) -> Res<Item> {
        let Some(&code) = args.first() else {
            return Err(self.bad_call(global, "missing type code"));
        };
        let code = self
            .text(code)
            .ok_or_else(|| self.mismatch("str type code", code))?;
        let dtype = self.parse_dtype(&code)?;
        self.alloc(Obj::DType(dtype), 0)
    }

    /// `scalar(dtype, payload)`: a numpy scalar, as a 0-d array. numpy has no scalars of the
    /// object dtype (indexing an object array returns the element itself), so `'O'` is an error.
    pub(crate) fn numpy_scalar(&mut self, global: Global, args: &[Item]) -> Res<Item> {
        let [dtype, payload] = args[..] else {
            return Err(self.bad_call(
                global,
                format!("expected 2 arguments, found {}", args.len()),
            ));
        };
        let dtype = self.numeric_dtype(dtype, global)?;
        let data = self.bytes_of(payload, "bytes payload")?;
        let array = self.checked_array(Vec::new(), dtype, data, false)?;
        self.alloc(Obj::Array(array), 0)
    }

    /// `_frombuffer(buffer, dtype, shape, order)`.
    pub(crate) fn frombuffer(&mut self, global: Global, args: &[Item]) -> Res<Item> {
        let [buffer, dtype, shape, order] = args[..] else {
            return Err(self.bad_call(
                global,
                format!("expected 4 arguments, found {}", args.len()),
            ));
        };
        let data = self.bytes_of(buffer, "bytes buffer")?;
        let dtype = self.numeric_dtype(dtype, global)?;
        let shape = self.shape(shape)?;
        let fortran_order = match self.text(order).as_deref() {
            Some("C") => false,
            Some("F") => true,
            _ => return Err(self.bad_call(global, "order must be 'C' or 'F'")),
        };
        let n = shape.len() * 8;
        let array = self.checked_array(shape, dtype, data, fortran_order)?;
        self.alloc(Obj::Array(array), n)
    }

    /// `BUILD` on the array at arena slot `id`: a numeric array, or an object array when the
    /// state's dtype is `'O'`.
    pub(crate) fn build_array(&mut self, id: usize, state: Item) -> Res<()> {
        let built = self.array_state(state)?;
        self.arena[id] = built;
        Ok(())
    }

    /// `BUILD` on the dtype `dtype` at arena slot `id`.
    pub(crate) fn build_dtype(&mut self, id: usize, dtype: ElemType, state: Item) -> Res<()> {
        let big_endian = self.dtype_state(dtype, state)?;
        let built = match dtype {
            ElemType::Numeric(d) => ElemType::Numeric(DType {
                kind: d.kind,
                big_endian,
            }),
            // Object references have no byte order.
            ElemType::Object => ElemType::Object,
        };
        self.arena[id] = Obj::DType(built);
        Ok(())
    }

    /// `ndarray.__setstate__((version, shape, dtype, is_fortran, rawdata))`; the version is
    /// optional, as in numpy. `rawdata` is bytes for a numeric dtype and the list of the
    /// elements for the object dtype.
    fn array_state(&mut self, state: Item) -> Res<Obj> {
        let fields = self.tuple(state)?;
        let (shape, dtype, fortran, payload) = match fields[..] {
            [_, s, d, f, p] | [s, d, f, p] => (s, d, f, p),
            _ => {
                return Err(self.bad(format!(
                    "ndarray state has {} fields, expected 4 or 5",
                    fields.len()
                )))
            }
        };
        let shape = self.shape(shape)?;
        let dtype = self.elem_type(dtype)?;
        let fortran_order = self.int(fortran, "bool is_fortran")? != 0;
        self.charge(shape.len() * 8)?;
        match dtype {
            ElemType::Numeric(dtype) => {
                if let Item::Ref(id) = payload {
                    if let Obj::List(_) | Obj::Tuple(_) = self.arena[id] {
                        return Err(PickleError::BadArray {
                            offset: self.op_offset,
                            detail: format!(
                                "a {} payload for dtype {dtype}: only object arrays ('O') are \
                                 pickled as a list of elements",
                                self.arena[id].type_name()
                            ),
                        });
                    }
                }
                let data = self.bytes_of(payload, "bytes payload")?;
                let array = self.checked_array(shape, dtype, data, fortran_order)?;
                Ok(Obj::Array(array))
            }
            // The list is in C order whatever `fortran_order` says (numpy's `_getlist_pkl` and
            // `_setlist_pkl` both walk the array in C order), so it is kept as it is.
            ElemType::Object => {
                let items = self.object_items(&shape, payload)?;
                Ok(Obj::ObjectArray(ObjectArrayObj { shape, items }))
            }
        }
    }

    /// The elements of an object array of `shape`: the state's payload, which must be a list
    /// of exactly the product of `shape` elements. Copied (and charged) like a list.
    fn object_items(&self, shape: &[usize], payload: Item) -> Res<Vec<Item>> {
        let bad = |detail: String| PickleError::BadArray {
            offset: self.op_offset,
            detail,
        };
        let count = shape
            .iter()
            .try_fold(1usize, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| bad(format!("shape {shape:?} of an object array overflows")))?;
        let Item::Ref(id) = payload else {
            return Err(self.mismatch("list payload of an object array", payload));
        };
        let items = match &self.arena[id] {
            Obj::List(items) => items,
            Obj::Bytes(_) | Obj::Str8(_) | Obj::Str(_) => {
                return Err(bad(format!(
                    "a {} payload for the object dtype 'O': numpy pickles object arrays as a \
                     list of their elements",
                    self.arena[id].type_name()
                )))
            }
            _ => return Err(self.mismatch("list payload of an object array", payload)),
        };
        if items.len() != count {
            return Err(bad(format!(
                "shape {shape:?} of an object array needs {count} elements, payload list has {}",
                items.len()
            )));
        }
        self.charge(items.len() * ITEM)?;
        Ok(items.clone())
    }

    /// `dtype.__setstate__((version, byteorder, subarray, names, fields, ...))`: whether the
    /// byte order is big-endian, after checking that the dtype is not structured.
    fn dtype_state(&self, dtype: ElemType, state: Item) -> Res<bool> {
        let fields = self.tuple(state)?;
        let Some(&order) = fields.get(1) else {
            return Err(self.bad("dtype state has no byte order".into()));
        };
        let big_endian = match self.text(order).as_deref() {
            Some(">") => true,
            Some("<" | "|" | "=") => false,
            _ => return Err(self.bad("dtype byte order must be one of < > | =".into())),
        };
        // Sub-arrays, field names and fields belong to structured dtypes.
        if fields
            .iter()
            .skip(2)
            .take(3)
            .any(|f| !matches!(f, Item::None))
        {
            let code = match dtype {
                ElemType::Numeric(d) => d.kind.code(),
                ElemType::Object => "O8",
            };
            return Err(PickleError::UnsupportedDType {
                offset: self.op_offset,
                dtype: format!("structured {code}"),
            });
        }
        Ok(big_endian)
    }

    /// A dtype's type code: a numeric kind with an optional byte order, or the object dtype
    /// (`O`, and `O8` / `O4` as numpy writes it on 64- / 32-bit machines).
    fn parse_dtype(&self, code: &str) -> Res<ElemType> {
        let (big_endian, rest) = match code.as_bytes().first() {
            Some(b'>') => (true, &code[1..]),
            Some(b'<' | b'|' | b'=') => (false, &code[1..]),
            _ => (false, code),
        };
        if matches!(rest, "O" | "O8" | "O4") {
            return Ok(ElemType::Object);
        }
        let kind = ScalarKind::from_code(rest).ok_or_else(|| PickleError::UnsupportedDType {
            offset: self.op_offset,
            dtype: code.to_owned(),
        })?;
        Ok(ElemType::Numeric(DType { kind, big_endian }))
    }

    /// Bytes of an array whose shape and dtype are given, checked against the data present.
    fn array_size(&self, shape: &[usize], dtype: DType) -> Res<usize> {
        shape
            .iter()
            .try_fold(dtype.itemsize(), |acc, &d| acc.checked_mul(d))
            .filter(|&n| n <= isize::MAX as usize)
            .ok_or_else(|| PickleError::BadArray {
                offset: self.op_offset,
                detail: format!("shape {shape:?} of {dtype} overflows"),
            })
    }

    fn checked_array(
        &self,
        shape: Vec<usize>,
        dtype: DType,
        data: Arc<[u8]>,
        fortran_order: bool,
    ) -> Res<ArrayObj> {
        let nbytes = self.array_size(&shape, dtype)?;
        if data.len() != nbytes {
            return Err(PickleError::BadArray {
                offset: self.op_offset,
                detail: format!(
                    "shape {shape:?} of {dtype} needs {nbytes} bytes, payload has {}",
                    data.len()
                ),
            });
        }
        Ok(ArrayObj {
            shape,
            dtype,
            data,
            fortran_order,
        })
    }
}
