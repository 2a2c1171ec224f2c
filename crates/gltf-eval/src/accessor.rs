//! Buffers, buffer views and accessors (specification: "Buffers and Buffer Views", "Accessors",
//! including "Accessor Data Types", "Accessor Element Size", "Accessing Data from Buffer Views" and
//! "Sparse Accessors").
//!
//! Every accessor is read into `f64` values: floats are widened, normalized integers are converted
//! with the specification's formulas, other integers are taken as they are.

use gltf::json::accessor::{ComponentType, GenericComponentType, IndexComponentType, Type};
use gltf::json::validation::Checked;

use crate::{Document, EvalError};

/// Accessors without a buffer view hold implicit zeros; more elements than this are refused rather
/// than allocated.
const MAX_IMPLICIT_VALUES: u64 = 1 << 26;

/// The values of an accessor, element after element, each element's components in storage order
/// (column-major for matrices).
#[derive(Clone, Debug)]
pub(crate) struct Data {
    pub(crate) ty: Type,
    pub(crate) component: ComponentType,
    pub(crate) normalized: bool,
    pub(crate) values: Vec<f64>,
}

impl Data {
    /// The number of components of one element.
    pub(crate) fn width(&self) -> usize {
        self.ty.multiplicity()
    }

    /// The number of elements.
    pub(crate) fn count(&self) -> usize {
        self.values.len() / self.width()
    }

    /// Element `i`.
    pub(crate) fn element(&self, i: usize) -> &[f64] {
        let w = self.width();
        &self.values[i * w..(i + 1) * w]
    }
}

/// The glTF name of an accessor type.
pub(crate) fn type_name(ty: Type) -> &'static str {
    match ty {
        Type::Scalar => "SCALAR",
        Type::Vec2 => "VEC2",
        Type::Vec3 => "VEC3",
        Type::Vec4 => "VEC4",
        Type::Mat2 => "MAT2",
        Type::Mat3 => "MAT3",
        Type::Mat4 => "MAT4",
    }
}

/// The specification's short name of an effective component type (component type and `normalized`).
pub(crate) fn component_name(component: ComponentType, normalized: bool) -> &'static str {
    match (component, normalized) {
        (ComponentType::I8, false) => "sint8",
        (ComponentType::I8, true) => "snorm8",
        (ComponentType::U8, false) => "uint8",
        (ComponentType::U8, true) => "unorm8",
        (ComponentType::I16, false) => "sint16",
        (ComponentType::I16, true) => "snorm16",
        (ComponentType::U16, false) => "uint16",
        (ComponentType::U16, true) => "unorm16",
        (ComponentType::U32, _) => "uint32",
        (ComponentType::F32, _) => "float32",
    }
}

/// Byte offsets of an element's components from the element's first byte, and the element's byte
/// size.
///
/// Matrix columns start on 4-byte boundaries ("Accessor Element Size").
fn layout(ty: Type, component_size: usize) -> (Vec<usize>, usize) {
    let rows = match ty {
        Type::Mat2 => 2,
        Type::Mat3 => 3,
        Type::Mat4 => 4,
        _ => {
            let n = ty.multiplicity();
            return (
                (0..n).map(|i| i * component_size).collect(),
                n * component_size,
            );
        }
    };
    let column_bytes = (rows * component_size).div_ceil(4) * 4;
    let offsets = (0..rows)
        .flat_map(|c| (0..rows).map(move |r| c * column_bytes + r * component_size))
        .collect();
    (offsets, rows * column_bytes)
}

/// One component at `bytes[at..]`, converted as the specification's "Accessor Data Types" table
/// says; `None` when the bytes are not there.
fn component(bytes: &[u8], at: usize, component: ComponentType, normalized: bool) -> Option<f64> {
    let b = bytes.get(at..at + component.size())?;
    Some(match component {
        ComponentType::I8 => {
            let c = f64::from(b[0] as i8);
            if normalized {
                c.max(-127.0) / 127.0
            } else {
                c
            }
        }
        ComponentType::U8 => {
            let c = f64::from(b[0]);
            if normalized {
                c / 255.0
            } else {
                c
            }
        }
        ComponentType::I16 => {
            let c = f64::from(i16::from_le_bytes([b[0], b[1]]));
            if normalized {
                c.max(-32767.0) / 32767.0
            } else {
                c
            }
        }
        ComponentType::U16 => {
            let c = f64::from(u16::from_le_bytes([b[0], b[1]]));
            if normalized {
                c / 65535.0
            } else {
                c
            }
        }
        ComponentType::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        ComponentType::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
    })
}

impl Document {
    /// The bytes of buffer `buffer`: only the GLB-stored buffer (buffer 0 without `uri`, the BIN
    /// chunk) has any ("GLB-stored Buffer").
    fn buffer_data(&self, buffer: usize, referrer: &str) -> Result<&[u8], EvalError> {
        let buffers = &self.root.buffers;
        let b = buffers
            .get(buffer)
            .ok_or_else(|| EvalError::IndexOutOfRange {
                kind: "buffer",
                index: buffer,
                count: buffers.len(),
                referrer: referrer.to_string(),
            })?;
        if let Some(uri) = &b.uri {
            let shown: String = uri.chars().take(48).collect();
            let more = if shown.len() < uri.len() { "..." } else { "" };
            return Err(EvalError::Buffer {
                buffer,
                reason: format!(
                    "its data is at uri {shown:?}{more}; only the GLB-stored buffer \
                     (buffer 0 without a uri) is supported"
                ),
            });
        }
        if buffer != 0 {
            return Err(EvalError::Buffer {
                buffer,
                reason: "it has no uri and is not buffer 0, so it has no data source".into(),
            });
        }
        let bin = self.bin.as_deref().ok_or_else(|| EvalError::Buffer {
            buffer,
            reason: "it is the GLB-stored buffer but the GLB has no BIN chunk".into(),
        })?;
        let len = b.byte_length.0;
        if len > bin.len() as u64 {
            return Err(EvalError::Buffer {
                buffer,
                reason: format!(
                    "its byteLength is {len} but the BIN chunk has {} bytes",
                    bin.len()
                ),
            });
        }
        Ok(&bin[..len as usize])
    }

    /// The bytes of buffer view `view`, its `byteStride` and its offset into its buffer.
    fn view_data(
        &self,
        view: usize,
        referrer: &str,
    ) -> Result<(&[u8], Option<usize>, u64), EvalError> {
        let views = &self.root.buffer_views;
        let v = views.get(view).ok_or_else(|| EvalError::IndexOutOfRange {
            kind: "buffer view",
            index: view,
            count: views.len(),
            referrer: referrer.to_string(),
        })?;
        let data = self.buffer_data(v.buffer.value(), &format!("buffer view {view}"))?;
        let offset = v.byte_offset.map_or(0, |o| o.0);
        let end = offset
            .checked_add(v.byte_length.0)
            .filter(|&end| end <= data.len() as u64)
            .ok_or_else(|| EvalError::BufferView {
                view,
                reason: format!(
                    "bytes {offset}..{} lie outside buffer {}, which has {} bytes",
                    offset.saturating_add(v.byte_length.0),
                    v.buffer.value(),
                    data.len()
                ),
            })?;
        let stride = v.byte_stride.map(|s| s.0);
        if let Some(s) = stride {
            if !(4..=252).contains(&s) || s % 4 != 0 {
                return Err(EvalError::BufferView {
                    view,
                    reason: format!("byteStride {s} is not a multiple of 4 in 4..=252"),
                });
            }
        }
        Ok((&data[offset as usize..end as usize], stride, offset))
    }

    /// Reads accessor `index`, referenced by `referrer` (for the error when the index is out of
    /// range).
    pub(crate) fn read_accessor(&self, index: usize, referrer: &str) -> Result<Data, EvalError> {
        let accessors = &self.root.accessors;
        let acc = accessors
            .get(index)
            .ok_or_else(|| EvalError::IndexOutOfRange {
                kind: "accessor",
                index,
                count: accessors.len(),
                referrer: referrer.to_string(),
            })?;
        let err = |reason: String| EvalError::Accessor {
            accessor: index,
            reason,
        };
        let Checked::Valid(GenericComponentType(comp)) = acc.component_type else {
            return Err(err("componentType is not a glTF 2.0 component type".into()));
        };
        let Checked::Valid(ty) = acc.type_ else {
            return Err(err("type is not a glTF 2.0 accessor type".into()));
        };
        let normalized = acc.normalized;
        if normalized && matches!(comp, ComponentType::U32 | ComponentType::F32) {
            return Err(err(format!(
                "normalized is true for a {} accessor",
                component_name(comp, false)
            )));
        }
        let count = acc.count.0;
        if count == 0 {
            return Err(err("count is 0".into()));
        }
        let width = ty.multiplicity();
        let size = comp.size();
        let (offsets, element_size) = layout(ty, size);
        let read_element =
            |bytes: &[u8], base: usize, i: u64, out: &mut Vec<f64>| -> Result<(), EvalError> {
                for (k, &off) in offsets.iter().enumerate() {
                    let v = component(bytes, base + off, comp, normalized)
                        .ok_or_else(|| err(format!("element {i} lies outside its buffer view")))?;
                    if !v.is_finite() {
                        return Err(err(format!("element {i} component {k} is {v}")));
                    }
                    out.push(v);
                }
                Ok(())
            };

        let mut values;
        match acc.buffer_view {
            Some(view) => {
                let view = view.value();
                let (bytes, stride, view_offset) =
                    self.view_data(view, &format!("accessor {index}"))?;
                let offset = acc.byte_offset.map_or(0, |o| o.0);
                if offset % size as u64 != 0 || view_offset % size as u64 != 0 {
                    return Err(err(format!(
                        "byteOffset {offset} or buffer view {view}'s byteOffset {view_offset} \
                         is not a multiple of the component size {size}"
                    )));
                }
                let stride = stride.unwrap_or(element_size);
                if stride < element_size {
                    return Err(err(format!(
                        "buffer view {view}'s byteStride {stride} is less than \
                         the element size {element_size}"
                    )));
                }
                let needed = (count - 1)
                    .checked_mul(stride as u64)
                    .and_then(|v| v.checked_add(offset))
                    .and_then(|v| v.checked_add(element_size as u64));
                match needed {
                    Some(n) if n <= bytes.len() as u64 => {}
                    _ => {
                        return Err(err(format!(
                            "{count} elements of {element_size} bytes at offset {offset} \
                             with stride {stride} need more than the {} bytes \
                             of buffer view {view}",
                            bytes.len()
                        )))
                    }
                }
                values = Vec::with_capacity(count as usize * width);
                for i in 0..count {
                    read_element(bytes, (offset + i * stride as u64) as usize, i, &mut values)?;
                }
            }
            None => {
                if acc.byte_offset.is_some() {
                    return Err(err("byteOffset is defined without a bufferView".into()));
                }
                if count.saturating_mul(width as u64) > MAX_IMPLICIT_VALUES {
                    return Err(err(format!(
                        "{count} implicit zero elements are more than this reader allocates"
                    )));
                }
                values = vec![0.0; count as usize * width];
            }
        }

        if let Some(sparse) = &acc.sparse {
            let sparse_count = sparse.count.0;
            if sparse_count == 0 || sparse_count > count {
                return Err(err(format!(
                    "sparse.count {sparse_count} is not in 1..={count}"
                )));
            }
            let Checked::Valid(IndexComponentType(index_comp)) = sparse.indices.component_type
            else {
                return Err(err(
                    "sparse.indices.componentType is not a glTF 2.0 component type".into(),
                ));
            };
            if !matches!(
                index_comp,
                ComponentType::U8 | ComponentType::U16 | ComponentType::U32
            ) {
                return Err(err(
                    "sparse.indices.componentType is not an unsigned integer type".into(),
                ));
            }
            let index_size = index_comp.size() as u64;
            let indices_view = sparse.indices.buffer_view.value();
            let (index_bytes, _, _) =
                self.view_data(indices_view, &format!("accessor {index} sparse.indices"))?;
            let indices_offset = sparse.indices.byte_offset.0;
            let values_view = sparse.values.buffer_view.value();
            let (value_bytes, _, _) =
                self.view_data(values_view, &format!("accessor {index} sparse.values"))?;
            let values_offset = sparse.values.byte_offset.0;
            let fits = |offset: u64, each: u64, len: usize| {
                sparse_count
                    .checked_mul(each)
                    .and_then(|v| v.checked_add(offset))
                    .is_some_and(|end| end <= len as u64)
            };
            if !fits(indices_offset, index_size, index_bytes.len()) {
                return Err(err(format!(
                    "the {sparse_count} sparse indices do not fit in buffer view {indices_view}"
                )));
            }
            if !fits(values_offset, element_size as u64, value_bytes.len()) {
                return Err(err(format!(
                    "the {sparse_count} sparse values do not fit in buffer view {values_view}"
                )));
            }
            let mut previous: Option<u64> = None;
            for j in 0..sparse_count {
                let at = (indices_offset + j * index_size) as usize;
                let target = component(index_bytes, at, index_comp, false)
                    .ok_or_else(|| err(format!("sparse index {j} lies outside its buffer view")))?
                    as u64;
                if target >= count || previous.is_some_and(|p| target <= p) {
                    return Err(err(format!(
                        "sparse index {j} is {target}: indices must increase strictly \
                         and stay below {count}"
                    )));
                }
                previous = Some(target);
                let mut element = Vec::with_capacity(width);
                read_element(
                    value_bytes,
                    (values_offset + j * element_size as u64) as usize,
                    target,
                    &mut element,
                )?;
                let start = target as usize * width;
                values[start..start + width].copy_from_slice(&element);
            }
        }
        Ok(Data {
            ty,
            component: comp,
            normalized,
            values,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrix_columns_are_padded_to_four_bytes() {
        let (offsets, size) = layout(Type::Mat3, 1);
        assert_eq!(size, 12);
        assert_eq!(offsets, vec![0, 1, 2, 4, 5, 6, 8, 9, 10]);
        let (offsets, size) = layout(Type::Mat2, 1);
        assert_eq!((offsets, size), (vec![0, 1, 4, 5], 8));
        let (offsets, size) = layout(Type::Mat3, 2);
        assert_eq!((offsets, size), (vec![0, 2, 4, 8, 10, 12, 16, 18, 20], 24));
        let (_, size) = layout(Type::Mat4, 4);
        assert_eq!(size, 64);
        let (offsets, size) = layout(Type::Vec3, 2);
        assert_eq!((offsets, size), (vec![0, 2, 4], 6));
    }

    #[test]
    fn normalized_conversions_follow_the_specification() {
        let c = |bytes: &[u8], comp| component(bytes, 0, comp, true).unwrap();
        assert_eq!(c(&[0x81], ComponentType::I8), -1.0); // -127
        assert_eq!(c(&[0x80], ComponentType::I8), -1.0); // -128 clamps to -127
        assert_eq!(c(&[127], ComponentType::I8), 1.0);
        assert_eq!(c(&[255], ComponentType::U8), 1.0);
        assert_eq!(c(&[51], ComponentType::U8), 0.2);
        assert_eq!(c(&0x8000u16.to_le_bytes(), ComponentType::I16), -1.0);
        assert_eq!(c(&65535u16.to_le_bytes(), ComponentType::U16), 1.0);
        assert_eq!(component(&[200], 0, ComponentType::U8, false), Some(200.0));
        assert_eq!(component(&[200], 1, ComponentType::U8, false), None);
    }
}
