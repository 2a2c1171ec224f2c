//! The arena to the returned tree: [`Machine::value_of`] turns the item `STOP` popped into a
//! [`Value`], charging every node against the budget. It is the only recursive part of the
//! reader, and it stops at [`MAX_DEPTH`] levels, which also turns self-referencing containers
//! into an error.

use super::state::{Item, Machine, Obj, Res, VALUE};
use crate::error::PickleError;
use crate::limits::MAX_DEPTH;
use crate::ndarray::{NdArray, ObjectArray};
use crate::text::latin1;
use crate::value::Value;

impl Machine<'_> {
    /// The plain-data value of `item`, `depth` levels below the top of the tree.
    pub(crate) fn value_of(&mut self, item: Item, depth: usize) -> Res<Value> {
        self.charge(VALUE)?;
        let id = match item {
            Item::None => return Ok(Value::None),
            Item::Bool(b) => return Ok(Value::Bool(b)),
            Item::Int(v) => return Ok(Value::Int(v)),
            Item::Float(v) => return Ok(Value::Float(v)),
            Item::Ref(id) => id,
        };
        let offset = self.origin[id];
        self.op_offset = offset;
        if depth >= MAX_DEPTH {
            return Err(PickleError::TooDeep {
                offset,
                limit: MAX_DEPTH,
            });
        }
        let no_value = |what| PickleError::UnsupportedValue { offset, what };
        Ok(match &self.arena[id] {
            Obj::Str(s) => {
                let s = s.clone();
                self.charge(s.len())?;
                Value::Str(s)
            }
            Obj::Str8(b) => {
                let s = latin1(b);
                self.charge(s.len())?;
                Value::Str(s)
            }
            Obj::Bytes(b) => {
                let b = b.to_vec();
                self.charge(b.len())?;
                Value::Bytes(b)
            }
            Obj::Tuple(items) => {
                let items = items.clone();
                Value::Tuple(self.values_of(items, depth)?)
            }
            Obj::List(items) => {
                let items = items.clone();
                Value::List(self.values_of(items, depth)?)
            }
            Obj::Set(items) => {
                let items = items.clone();
                Value::Set(self.values_of(items, depth)?)
            }
            Obj::Dict(pairs) => {
                let pairs = pairs.clone();
                Value::Dict(self.pairs_of(pairs, depth)?)
            }
            Obj::Array(a) => {
                let a = a.clone();
                self.charge(a.shape.len() * 8)?;
                Value::Array(NdArray {
                    shape: a.shape,
                    dtype: a.dtype,
                    data: a.data,
                    fortran_order: a.fortran_order,
                })
            }
            Obj::ObjectArray(a) => {
                let (shape, items) = (a.shape.clone(), a.items.clone());
                self.charge(shape.len() * 8)?;
                Value::ObjectArray(ObjectArray {
                    shape,
                    items: self.values_of(items, depth)?,
                })
            }
            Obj::Ch(Some(x)) => {
                let x = *x;
                self.ch_value(x, offset, depth)?
            }
            Obj::Ch(None) => return Err(no_value("chumpy Ch without state")),
            Obj::Sparse(_, Some(s)) => {
                let s = s.clone();
                self.charge((s.indptr.len() + s.indices.len() + s.data.len()) * 8)?;
                Value::Sparse(s)
            }
            Obj::Sparse(..) => return Err(no_value("sparse matrix without state")),
            Obj::Global(_) => return Err(no_value("global")),
            Obj::DType(_) => return Err(no_value("numpy dtype")),
        })
    }

    /// The values of the elements of a container at `depth`.
    fn values_of(&mut self, items: Vec<Item>, depth: usize) -> Res<Vec<Value>> {
        let mut out = Vec::with_capacity(items.len());
        for item in items {
            out.push(self.value_of(item, depth + 1)?);
        }
        Ok(out)
    }

    /// The key/value pairs of a dict at `depth`.
    fn pairs_of(&mut self, pairs: Vec<(Item, Item)>, depth: usize) -> Res<Vec<(Value, Value)>> {
        let mut out = Vec::with_capacity(pairs.len());
        for (k, v) in pairs {
            let k = self.value_of(k, depth + 1)?;
            let v = self.value_of(v, depth + 1)?;
            out.push((k, v));
        }
        Ok(out)
    }

    /// A chumpy `Ch` (created at `offset`, at `depth`) is the array in its `x`.
    fn ch_value(&mut self, x: Item, offset: usize, depth: usize) -> Res<Value> {
        match self.value_of(x, depth + 1)? {
            array @ Value::Array(_) => Ok(array),
            other => Err(PickleError::BadArray {
                offset,
                detail: format!("chumpy Ch 'x' is a {}, expected ndarray", other.type_name()),
            }),
        }
    }
}
