//! Globals and object construction: `GLOBAL` and `STACK_GLOBAL` look the name up in the
//! allow-list ([`crate::global`]); `REDUCE`, `NEWOBJ`/`NEWOBJ_EX` and `BUILD` dispatch on the
//! global's role to the reconstructors of numpy, scipy, chumpy and the builtins
//! ([`crate::reconstruct`]), which build plain data instead of calling anything.

use super::state::{Item, Machine, Obj, Res};
use crate::error::PickleError;
use crate::global::Global;

impl Machine<'_> {
    /// `GLOBAL`, `STACK_GLOBAL`, `REDUCE`, `NEWOBJ`, `NEWOBJ_EX` and `BUILD`.
    pub(super) fn object_op(&mut self, op: u8) -> Res<()> {
        match op {
            b'c' => {
                let module = self.line_str()?;
                let name = self.line_str()?;
                self.push_global(module, name)
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                let (Some(module), Some(name)) = (self.text_str(module), self.text_str(name))
                else {
                    return Err(self.mismatch("str module and name", module));
                };
                self.push_global(&module, &name)
            }
            b'R' => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let result = self.reduce(callable, args)?;
                self.push(result)
            }
            0x81 => {
                let args = self.pop()?;
                let cls = self.pop()?;
                let result = self.new_object(cls, args)?;
                self.push(result)
            }
            0x92 => {
                let kwargs = self.pop()?;
                let args = self.pop()?;
                let cls = self.pop()?;
                let empty = match kwargs {
                    Item::Ref(id) => matches!(&self.arena[id], Obj::Dict(d) if d.is_empty()),
                    _ => false,
                };
                if !empty {
                    return Err(self.mismatch("empty kwargs dict", kwargs));
                }
                let result = self.new_object(cls, args)?;
                self.push(result)
            }
            b'b' => {
                let state = self.pop()?;
                let target = self.top()?;
                self.build(target, state)
            }
            _ => Err(self.unsupported()),
        }
    }

    fn push_global(&mut self, module: &str, name: &str) -> Res<()> {
        let global = Global::lookup(module, name).ok_or_else(|| PickleError::DisallowedGlobal {
            offset: self.op_offset,
            module: module.to_owned(),
            name: name.to_owned(),
        })?;
        let item = self.alloc(Obj::Global(global), 0)?;
        self.push(item)
    }

    /// `callable(*args)` for the allowed globals that are called.
    fn reduce(&mut self, callable: Item, args: Item) -> Res<Item> {
        let global = self
            .global(callable)
            .ok_or_else(|| self.mismatch("allowed global", callable))?;
        let args = self.tuple(args)?;
        match global {
            Global::Reconstruct => self.reconstruct_ndarray(global, &args),
            Global::DType => self.new_dtype(global, &args),
            Global::Scalar => self.numpy_scalar(global, &args),
            Global::FromBuffer => self.frombuffer(global, &args),
            Global::Set | Global::FrozenSet => self.new_set(global, &args),
            Global::Reconstructor => {
                // copyreg._reconstructor(cls, object, None) is object.__new__(cls).
                let [cls, base, state] = args[..] else {
                    return Err(self.bad_call(
                        global,
                        format!("expected 3 arguments, found {}", args.len()),
                    ));
                };
                if self.global(base) != Some(Global::Object) || !matches!(state, Item::None) {
                    return Err(self.bad_call(global, "only (cls, object, None) is supported"));
                }
                self.new_object(cls, Item::None)
            }
            Global::Encode => self.encode(global, &args),
            Global::NdArrayClass | Global::Csc | Global::Csr | Global::Ch | Global::Object => {
                Err(self.bad_call(global, "only NEWOBJ and BUILD construct this class"))
            }
        }
    }

    /// `cls.__new__(cls)` for the classes that are rebuilt from BUILD state. `args` is an empty
    /// tuple (NEWOBJ) or none (`_reconstructor`).
    fn new_object(&mut self, cls: Item, args: Item) -> Res<Item> {
        let global = self
            .global(cls)
            .ok_or_else(|| self.mismatch("allowed class", cls))?;
        if !matches!(args, Item::None) && !self.tuple(args)?.is_empty() {
            return Err(self.bad_call(global, "constructor arguments are not supported"));
        }
        match global {
            Global::Ch => self.new_ch(),
            Global::Csc | Global::Csr => self.new_sparse(global),
            _ => Err(self.bad_call(global, "not a class that NEWOBJ may create")),
        }
    }

    /// `obj.__setstate__(state)` for the objects that take BUILD state.
    fn build(&mut self, target: Item, state: Item) -> Res<()> {
        let Item::Ref(id) = target else {
            return Err(self.mismatch("object to build", target));
        };
        match &self.arena[id] {
            Obj::Array(_) | Obj::ObjectArray(_) => self.build_array(id, state),
            &Obj::DType(dtype) => self.build_dtype(id, dtype, state),
            Obj::Ch(_) => self.build_ch(id, state),
            &Obj::Sparse(class, _) => self.build_sparse(id, class, state),
            _ => Err(self.mismatch("ndarray, dtype, Ch or sparse matrix", target)),
        }
    }
}
