//! Hand-made GLB files: a JSON document written with `serde_json` and a BIN chunk of little-endian
//! data.

#![allow(dead_code)]

use serde_json::{json, Value};

/// The GLB header magic, `glTF`.
pub const MAGIC: u32 = 0x4654_6C67;
/// The JSON chunk type.
pub const CHUNK_JSON: u32 = 0x4E4F_534A;
/// The BIN chunk type.
pub const CHUNK_BIN: u32 = 0x004E_4942;

/// Packs a JSON chunk (padded with spaces) and an optional BIN chunk (padded with zeros) into a
/// GLB.
pub fn glb(json: &[u8], bin: Option<&[u8]>) -> Vec<u8> {
    let mut json = json.to_vec();
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let bin = bin.map(|b| {
        let mut b = b.to_vec();
        while b.len() % 4 != 0 {
            b.push(0);
        }
        b
    });
    let total = 12 + 8 + json.len() + bin.as_ref().map_or(0, |b| 8 + b.len());
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC.to_le_bytes());
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json);
    if let Some(b) = bin {
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
        out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
        out.extend_from_slice(&b);
    }
    assert_eq!(out.len(), total);
    out
}

/// Accumulates buffer views and accessors over one BIN buffer.
#[derive(Default)]
pub struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

fn components(ty: &str) -> usize {
    match ty {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" | "MAT2" => 4,
        "MAT3" => 9,
        "MAT4" => 16,
        other => panic!("unknown accessor type {other}"),
    }
}

impl Builder {
    pub fn new() -> Builder {
        Builder::default()
    }

    /// Appends `bytes` (4-byte aligned) as a new buffer view; returns its index.
    pub fn view(&mut self, bytes: &[u8]) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        self.views
            .push(json!({ "buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len() }));
        self.bin.extend_from_slice(bytes);
        self.views.len() - 1
    }

    /// Adds an accessor over a new buffer view holding `bytes`; returns its index.
    pub fn accessor(
        &mut self,
        bytes: &[u8],
        component_type: u32,
        count: usize,
        ty: &str,
        normalized: bool,
    ) -> usize {
        let view = self.view(bytes);
        let mut acc = json!({
            "bufferView": view, "componentType": component_type, "count": count, "type": ty,
        });
        if normalized {
            acc["normalized"] = json!(true);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    /// A float32 accessor of type `ty`, with `min` / `max`.
    pub fn f32s(&mut self, data: &[f32], ty: &str) -> usize {
        let n = components(ty);
        assert_eq!(data.len() % n, 0);
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        let index = self.accessor(&bytes, 5126, data.len() / n, ty, false);
        let min: Vec<f32> = (0..n)
            .map(|c| {
                data.iter()
                    .skip(c)
                    .step_by(n)
                    .copied()
                    .fold(f32::MAX, f32::min)
            })
            .collect();
        let max: Vec<f32> = (0..n)
            .map(|c| {
                data.iter()
                    .skip(c)
                    .step_by(n)
                    .copied()
                    .fold(f32::MIN, f32::max)
            })
            .collect();
        self.accessors[index]["min"] = json!(min);
        self.accessors[index]["max"] = json!(max);
        index
    }

    /// A uint8 accessor of type `ty`.
    pub fn u8s(&mut self, data: &[u8], ty: &str, normalized: bool) -> usize {
        let n = components(ty);
        self.accessor(data, 5121, data.len() / n, ty, normalized)
    }

    /// A uint16 accessor of type `ty`.
    pub fn u16s(&mut self, data: &[u16], ty: &str, normalized: bool) -> usize {
        let n = components(ty);
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(&bytes, 5123, data.len() / n, ty, normalized)
    }

    /// A uint32 accessor of type `ty`.
    pub fn u32s(&mut self, data: &[u32], ty: &str) -> usize {
        let n = components(ty);
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(&bytes, 5125, data.len() / n, ty, false)
    }

    /// The buffer view objects so far, to edit before [`Builder::finish`].
    pub fn views_mut(&mut self) -> &mut Vec<Value> {
        &mut self.views
    }

    /// The accessor objects so far, to edit before [`Builder::finish`].
    pub fn accessors_mut(&mut self) -> &mut Vec<Value> {
        &mut self.accessors
    }

    /// Completes `doc` (nodes, meshes, ...) with `asset`, `buffers`, `bufferViews` and `accessors`;
    /// returns the JSON and the BIN buffer, to edit before [`pack`].
    pub fn into_parts(self, mut doc: Value) -> (Value, Vec<u8>) {
        doc["asset"] = json!({ "version": "2.0" });
        if !self.bin.is_empty() {
            doc["buffers"] = json!([{ "byteLength": self.bin.len() }]);
            doc["bufferViews"] = json!(self.views);
            doc["accessors"] = json!(self.accessors);
        }
        (doc, self.bin)
    }

    /// [`Builder::into_parts`] packed into a GLB.
    pub fn finish(self, doc: Value) -> Vec<u8> {
        let (doc, bin) = self.into_parts(doc);
        pack(&doc, &bin)
    }
}

/// Packs a JSON document and a BIN buffer (omitted when empty) into a GLB.
pub fn pack(doc: &Value, bin: &[u8]) -> Vec<u8> {
    let text = serde_json::to_vec(doc).expect("JSON");
    glb(&text, (!bin.is_empty()).then_some(bin))
}

/// Asserts two points agree to within `tol` in every coordinate.
pub fn assert_point(actual: [f64; 3], expected: [f64; 3], tol: f64, what: &str) {
    for c in 0..3 {
        assert!(
            (actual[c] - expected[c]).abs() <= tol,
            "{what}: got {actual:?}, expected {expected:?} (coordinate {c} off by {})",
            (actual[c] - expected[c]).abs()
        );
    }
}

/// Asserts two row-major matrices agree to within `tol` in every entry.
pub fn assert_matrix(actual: &[[f64; 4]; 4], expected: &[[f64; 4]; 4], tol: f64, what: &str) {
    for r in 0..4 {
        for c in 0..4 {
            assert!(
                (actual[r][c] - expected[r][c]).abs() <= tol,
                "{what}: entry [{r}][{c}] is {} not {}\n got {actual:?}\n expected {expected:?}",
                actual[r][c],
                expected[r][c]
            );
        }
    }
}
