//! The machine's state and its primitives: stack slots ([`Item`]) and heap objects ([`Obj`]) in
//! a flat arena, the input cursor, the memory budget, the stack and mark frames, and typed
//! access to arena objects. Everything the opcode families and the reconstructors build on;
//! this file calls none of them.

use std::cell::Cell;
use std::collections::HashMap;
use std::sync::Arc;

use crate::error::PickleError;
use crate::global::Global;
use crate::limits::{BUDGET_BASE_BYTES, BUDGET_PER_INPUT_BYTE};
use crate::ndarray::DType;
use crate::sparse::SparseCsc;
use crate::text::{encode_latin1, latin1};
use crate::value::Value;

/// A stack slot: small scalars inline, everything else an index into the arena.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Item {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Ref(usize),
}

/// Array fields while the array is being built.
#[derive(Debug, Clone)]
pub(crate) struct ArrayObj {
    pub(crate) shape: Vec<usize>,
    pub(crate) dtype: DType,
    pub(crate) data: Arc<[u8]>,
    pub(crate) fortran_order: bool,
}

/// The element type of a numpy dtype object: a numeric [`DType`], or numpy's object dtype
/// (`'O'`), whose arrays hold references to other objects instead of bytes.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ElemType {
    Numeric(DType),
    Object,
}

/// Object-array fields: the shape and the elements in C order (`items.len()` is the product
/// of `shape`, validated by BUILD).
#[derive(Debug, Clone)]
pub(crate) struct ObjectArrayObj {
    pub(crate) shape: Vec<usize>,
    pub(crate) items: Vec<Item>,
}

/// A heap object in the arena.
#[derive(Debug)]
pub(crate) enum Obj {
    Str(String),
    /// Python 2 `str`: bytes, read as latin-1 where text is needed.
    Str8(Arc<[u8]>),
    Bytes(Arc<[u8]>),
    Tuple(Vec<Item>),
    List(Vec<Item>),
    Dict(Vec<(Item, Item)>),
    Set(Vec<Item>),
    Global(Global),
    DType(ElemType),
    /// A numeric array, or the placeholder `_reconstruct` makes before BUILD.
    Array(ArrayObj),
    /// A numpy array of dtype `object`, made by BUILD on a placeholder.
    ObjectArray(ObjectArrayObj),
    /// A chumpy `Ch`; `x` is set by BUILD.
    Ch(Option<Item>),
    /// A scipy sparse matrix of the given class; set by BUILD.
    Sparse(Global, Option<SparseCsc>),
}

impl Obj {
    pub(crate) fn type_name(&self) -> &'static str {
        match self {
            Obj::Str(_) => "str",
            Obj::Str8(_) => "str (python 2)",
            Obj::Bytes(_) => "bytes",
            Obj::Tuple(_) => "tuple",
            Obj::List(_) => "list",
            Obj::Dict(_) => "dict",
            Obj::Set(_) => "set",
            Obj::Global(_) => "global",
            Obj::DType(_) => "numpy dtype",
            Obj::Array(_) => "ndarray",
            Obj::ObjectArray(_) => "numpy object array",
            Obj::Ch(_) => "chumpy Ch",
            Obj::Sparse(..) => "sparse matrix",
        }
    }
}

/// The type name of a stack slot, for errors.
pub(crate) fn item_type(arena: &[Obj], item: Item) -> &'static str {
    match item {
        Item::None => "none",
        Item::Bool(_) => "bool",
        Item::Int(_) => "int",
        Item::Float(_) => "float",
        Item::Ref(id) => arena[id].type_name(),
    }
}

/// Bytes charged per stack slot, container element or memo entry (the latter twice).
pub(crate) const ITEM: usize = std::mem::size_of::<Item>();
/// Bytes charged per arena object, besides its payload.
pub(crate) const OBJ: usize = std::mem::size_of::<Obj>();
/// Bytes charged per node of the returned tree.
pub(crate) const VALUE: usize = std::mem::size_of::<Value>();

/// The virtual machine: the input, the stack with its mark frames, the memo and the arena of
/// objects, with the budget every allocation is charged to.
pub(crate) struct Machine<'a> {
    pub(crate) input: &'a [u8],
    pub(crate) pos: usize,
    /// Offset of the opcode being executed, for errors.
    pub(crate) op_offset: usize,
    pub(crate) op_name: &'static str,
    pub(crate) stack: Vec<Item>,
    /// Stack length at each MARK.
    pub(crate) marks: Vec<usize>,
    pub(crate) memo: HashMap<u64, Item>,
    pub(crate) arena: Vec<Obj>,
    /// Offset of the opcode that created each arena object.
    pub(crate) origin: Vec<usize>,
    /// Bytes charged for the arena, containers, memo and returned tree (the stack and marks are
    /// added live in `check_budget`). Copies made while reading objects (argument tuples, state
    /// dicts) are charged too, which also bounds the total work.
    charged: Cell<usize>,
    limit: usize,
}

pub(crate) type Res<T> = Result<T, PickleError>;

impl<'a> Machine<'a> {
    pub(crate) fn new(input: &'a [u8]) -> Self {
        let limit = input
            .len()
            .saturating_mul(BUDGET_PER_INPUT_BYTE)
            .saturating_add(BUDGET_BASE_BYTES);
        Machine {
            input,
            pos: 0,
            op_offset: 0,
            op_name: "",
            stack: Vec::new(),
            marks: Vec::new(),
            memo: HashMap::new(),
            arena: Vec::new(),
            origin: Vec::new(),
            charged: Cell::new(0),
            limit,
        }
    }

    // --- resource accounting -----------------------------------------------------------------

    pub(crate) fn charge(&self, bytes: usize) -> Res<()> {
        self.charged.set(self.charged.get().saturating_add(bytes));
        self.check_budget()
    }

    pub(crate) fn check_budget(&self) -> Res<()> {
        let live = self
            .charged
            .get()
            .saturating_add((self.stack.len() + self.marks.len()) * ITEM);
        if live > self.limit {
            return Err(PickleError::OverBudget {
                offset: self.op_offset,
                limit: self.limit,
            });
        }
        Ok(())
    }

    pub(crate) fn alloc(&mut self, obj: Obj, payload: usize) -> Res<Item> {
        self.charge(OBJ + payload)?;
        self.arena.push(obj);
        self.origin.push(self.op_offset);
        Ok(Item::Ref(self.arena.len() - 1))
    }

    // --- input -------------------------------------------------------------------------------

    pub(crate) fn take(&mut self, n: u64, what: &'static str) -> Res<&'a [u8]> {
        let available = self.input.len() - self.pos;
        match usize::try_from(n) {
            Ok(n) if n <= available => {
                let s = &self.input[self.pos..self.pos + n];
                self.pos += n;
                Ok(s)
            }
            _ => Err(PickleError::Truncated {
                offset: self.pos,
                what,
                needed: n,
                available,
            }),
        }
    }

    pub(crate) fn take_array<const N: usize>(&mut self, what: &'static str) -> Res<[u8; N]> {
        Ok(self
            .take(N as u64, what)?
            .try_into()
            .expect("take returns N bytes"))
    }

    pub(crate) fn u8(&mut self) -> Res<u8> {
        Ok(self.take_array::<1>(self.op_name)?[0])
    }

    pub(crate) fn u16(&mut self) -> Res<u16> {
        Ok(u16::from_le_bytes(self.take_array(self.op_name)?))
    }

    pub(crate) fn u32(&mut self) -> Res<u32> {
        Ok(u32::from_le_bytes(self.take_array(self.op_name)?))
    }

    pub(crate) fn u64(&mut self) -> Res<u64> {
        Ok(u64::from_le_bytes(self.take_array(self.op_name)?))
    }

    pub(crate) fn i32_len(&mut self) -> Res<u64> {
        let n = i32::from_le_bytes(self.take_array(self.op_name)?);
        u64::try_from(n).map_err(|_| self.bad(format!("negative length {n}")))
    }

    /// A newline-terminated argument (protocol 0), without the newline.
    pub(crate) fn line(&mut self) -> Res<&'a [u8]> {
        let rest = &self.input[self.pos..];
        match rest.iter().position(|&b| b == b'\n') {
            Some(n) => {
                self.pos += n + 1;
                Ok(&rest[..n])
            }
            None => Err(PickleError::Truncated {
                offset: self.pos,
                what: self.op_name,
                needed: rest.len() as u64 + 1,
                available: rest.len(),
            }),
        }
    }

    pub(crate) fn line_str(&mut self) -> Res<&'a str> {
        let line = self.line()?;
        std::str::from_utf8(line).map_err(|_| self.bad("argument is not utf-8".into()))
    }

    // --- errors ------------------------------------------------------------------------------

    pub(crate) fn bad(&self, detail: String) -> PickleError {
        PickleError::BadArgument {
            offset: self.op_offset,
            opcode: self.op_name,
            detail,
        }
    }

    pub(crate) fn mismatch(&self, expected: &'static str, found: Item) -> PickleError {
        PickleError::TypeMismatch {
            offset: self.op_offset,
            opcode: self.op_name,
            expected,
            found: item_type(&self.arena, found),
        }
    }

    pub(crate) fn bad_call(&self, global: Global, detail: impl Into<String>) -> PickleError {
        PickleError::BadCall {
            offset: self.op_offset,
            opcode: self.op_name,
            global: global.name(),
            detail: detail.into(),
        }
    }

    /// The opcode being executed is one the reader does not implement (see the crate docs).
    pub(crate) fn unsupported(&self) -> PickleError {
        PickleError::UnsupportedOpcode {
            offset: self.op_offset,
            name: self.op_name,
        }
    }

    // --- stack -------------------------------------------------------------------------------

    pub(crate) fn push(&mut self, item: Item) -> Res<()> {
        self.stack.push(item);
        self.check_budget()
    }

    /// Bottom of the current mark frame: items below it belong to an enclosing MARK and, as in
    /// Python 3's unpickler, cannot be popped until that mark is consumed.
    pub(crate) fn frame_base(&self) -> usize {
        self.marks.last().copied().unwrap_or(0)
    }

    pub(crate) fn pop(&mut self) -> Res<Item> {
        if self.stack.len() <= self.frame_base() {
            return Err(PickleError::StackUnderflow {
                offset: self.op_offset,
                opcode: self.op_name,
            });
        }
        Ok(self.stack.pop().expect("stack is above the frame base"))
    }

    pub(crate) fn top(&self) -> Res<Item> {
        if self.stack.len() <= self.frame_base() {
            return Err(PickleError::StackUnderflow {
                offset: self.op_offset,
                opcode: self.op_name,
            });
        }
        Ok(*self.stack.last().expect("stack is above the frame base"))
    }

    pub(crate) fn pop_mark(&mut self) -> Res<Vec<Item>> {
        let Some(base) = self.marks.pop() else {
            return Err(PickleError::MissingMark {
                offset: self.op_offset,
                opcode: self.op_name,
            });
        };
        Ok(self.stack.split_off(base))
    }

    // --- object access -----------------------------------------------------------------------

    pub(crate) fn text(&self, item: Item) -> Option<String> {
        match item {
            Item::Ref(id) => match &self.arena[id] {
                Obj::Str(s) => Some(s.clone()),
                Obj::Str8(b) => Some(latin1(b)),
                _ => None,
            },
            _ => None,
        }
    }

    pub(crate) fn tuple(&self, item: Item) -> Res<Vec<Item>> {
        match item {
            Item::Ref(id) => match &self.arena[id] {
                Obj::Tuple(items) => {
                    self.charge(items.len() * ITEM)?;
                    Ok(items.clone())
                }
                _ => Err(self.mismatch("tuple", item)),
            },
            _ => Err(self.mismatch("tuple", item)),
        }
    }

    pub(crate) fn int(&self, item: Item, expected: &'static str) -> Res<i64> {
        match item {
            Item::Int(v) => Ok(v),
            Item::Bool(b) => Ok(i64::from(b)),
            _ => Err(self.mismatch(expected, item)),
        }
    }

    pub(crate) fn global(&self, item: Item) -> Option<Global> {
        match item {
            Item::Ref(id) => match self.arena[id] {
                Obj::Global(g) => Some(g),
                _ => None,
            },
            _ => None,
        }
    }

    /// Raw bytes of a bytes-like item: `bytes`/`bytearray`, Python 2 `str`, or text that
    /// encodes as latin-1 (how numpy turns a `str` payload back into bytes).
    pub(crate) fn bytes_of(&mut self, item: Item, expected: &'static str) -> Res<Arc<[u8]>> {
        let Item::Ref(id) = item else {
            return Err(self.mismatch(expected, item));
        };
        match &self.arena[id] {
            Obj::Bytes(b) | Obj::Str8(b) => Ok(b.clone()),
            Obj::Str(s) => {
                let encoded = encode_latin1(s)
                    .ok_or_else(|| self.bad("text payload is not latin-1".into()))?;
                self.charge(encoded.len())?;
                Ok(encoded.into())
            }
            _ => Err(self.mismatch(expected, item)),
        }
    }

    /// The element type of a numpy dtype object, numeric or object.
    pub(crate) fn elem_type(&self, item: Item) -> Res<ElemType> {
        match item {
            Item::Ref(id) => match self.arena[id] {
                Obj::DType(t) => Ok(t),
                _ => Err(self.mismatch("numpy dtype", item)),
            },
            _ => Err(self.mismatch("numpy dtype", item)),
        }
    }

    /// A numeric dtype, for the reconstructors that read raw bytes (`global`); the object
    /// dtype has no raw-bytes form and is an error there.
    pub(crate) fn numeric_dtype(&self, item: Item, global: Global) -> Res<DType> {
        match self.elem_type(item)? {
            ElemType::Numeric(dtype) => Ok(dtype),
            ElemType::Object => Err(self.bad_call(
                global,
                "the object dtype 'O' has no raw-bytes form (object arrays are read only \
                 from _reconstruct + BUILD)",
            )),
        }
    }

    pub(crate) fn shape(&self, item: Item) -> Res<Vec<usize>> {
        let dims = self.tuple(item)?;
        dims.iter()
            .map(|&d| {
                let v = self.int(d, "int dimension")?;
                usize::try_from(v).map_err(|_| self.bad(format!("negative dimension {v}")))
            })
            .collect()
    }

    /// Whether `item` is the text `key` (Python 3 `str`, or Python 2 `str` read as latin-1).
    pub(crate) fn text_eq(&self, item: Item, key: &str) -> bool {
        match item {
            Item::Ref(id) => match &self.arena[id] {
                Obj::Str(s) => s == key,
                Obj::Str8(b) => b.len() <= 2 * key.len() && latin1(b) == key,
                _ => false,
            },
            _ => false,
        }
    }

    pub(crate) fn dict_lookup(&self, dict: &[(Item, Item)], key: &str) -> Option<Item> {
        dict.iter()
            .rev()
            .find(|(k, _)| self.text_eq(*k, key))
            .map(|&(_, v)| v)
    }
    /// Python 3 `str` only (module and name of `STACK_GLOBAL`, the text of `_codecs.encode`).
    pub(crate) fn text_str(&self, item: Item) -> Option<String> {
        match item {
            Item::Ref(id) => match &self.arena[id] {
                Obj::Str(s) => Some(s.clone()),
                _ => None,
            },
            _ => None,
        }
    }

    /// The instance dict of a BUILD state: a dict, or `(dict, None)`.
    pub(crate) fn state_dict(&self, state: Item) -> Res<Vec<(Item, Item)>> {
        let state = match state {
            Item::Ref(id) => match &self.arena[id] {
                Obj::Tuple(t) if t.len() == 2 && matches!(t[1], Item::None) => t[0],
                _ => state,
            },
            _ => state,
        };
        match state {
            Item::Ref(id) => match &self.arena[id] {
                Obj::Dict(d) => {
                    self.charge(d.len() * 2 * ITEM)?;
                    Ok(d.clone())
                }
                _ => Err(self.mismatch("state dict", state)),
            },
            _ => Err(self.mismatch("state dict", state)),
        }
    }
}
