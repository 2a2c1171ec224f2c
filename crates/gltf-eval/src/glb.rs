//! The GLB container (specification: "GLB File Format Specification"): a 12-byte header, a JSON
//! chunk and an optional BIN chunk, little endian, chunks aligned to 4 bytes.

use crate::EvalError;

/// `glTF` read as a little-endian `u32`.
pub(crate) const MAGIC: u32 = 0x4654_6C67;
/// The chunk type of the JSON chunk (`JSON`).
pub(crate) const CHUNK_JSON: u32 = 0x4E4F_534A;
/// The chunk type of the binary buffer chunk (`BIN\0`).
pub(crate) const CHUNK_BIN: u32 = 0x004E_4942;

/// The chunks of a GLB the evaluator uses.
pub(crate) struct Chunks<'a> {
    pub(crate) json: &'a [u8],
    pub(crate) bin: Option<&'a [u8]>,
}

fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    let b = bytes.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

fn chunk_name(kind: u32) -> String {
    match kind {
        CHUNK_JSON => "JSON".into(),
        CHUNK_BIN => "BIN".into(),
        other => format!("{other:#010x}"),
    }
}

/// Splits a GLB into its JSON and BIN chunks, checking the header and the chunk layout.
///
/// Chunks of unknown type after the first two are skipped, as the specification requires.
pub(crate) fn split(bytes: &[u8]) -> Result<Chunks<'_>, EvalError> {
    let (Some(magic), Some(version), Some(length)) =
        (u32_at(bytes, 0), u32_at(bytes, 4), u32_at(bytes, 8))
    else {
        return Err(EvalError::TooShort { len: bytes.len() });
    };
    if magic != MAGIC {
        return Err(EvalError::BadMagic { found: magic });
    }
    if version != 2 {
        return Err(EvalError::GlbVersion { version });
    }
    let length = length as usize;
    if length > bytes.len() {
        return Err(EvalError::Truncated {
            what: "the GLB (length from its header)".into(),
            start: 0,
            end: length as u64,
            len: bytes.len() as u64,
        });
    }
    if length < bytes.len() {
        return Err(EvalError::Glb {
            reason: format!(
                "the header gives a length of {length} bytes but there are {}",
                bytes.len()
            ),
        });
    }
    if length < 12 {
        return Err(EvalError::Glb {
            reason: format!("the header gives a length of {length}, less than the header"),
        });
    }
    let mut json = None;
    let mut bin = None;
    let mut pos = 12usize;
    let mut index = 0usize;
    while pos < length {
        let (Some(chunk_len), Some(kind)) = (u32_at(bytes, pos), u32_at(bytes, pos + 4)) else {
            return Err(EvalError::Truncated {
                what: format!("the header of chunk {index}"),
                start: pos as u64,
                end: pos as u64 + 8,
                len: length as u64,
            });
        };
        let start = pos + 8;
        let end = start as u64 + u64::from(chunk_len);
        if end > length as u64 {
            return Err(EvalError::Truncated {
                what: format!("the data of chunk {index} ({})", chunk_name(kind)),
                start: start as u64,
                end,
                len: length as u64,
            });
        }
        if chunk_len % 4 != 0 {
            return Err(EvalError::Glb {
                reason: format!(
                    "chunk {index} ({}) is {chunk_len} bytes, not a multiple of 4",
                    chunk_name(kind)
                ),
            });
        }
        let data = &bytes[start..end as usize];
        match (index, kind) {
            (0, CHUNK_JSON) => json = Some(data),
            (0, other) => {
                return Err(EvalError::Glb {
                    reason: format!("the first chunk is of type {}, not JSON", chunk_name(other)),
                })
            }
            (1, CHUNK_BIN) => bin = Some(data),
            (_, CHUNK_JSON) => {
                return Err(EvalError::Glb {
                    reason: format!("chunk {index} is a second JSON chunk"),
                })
            }
            (_, CHUNK_BIN) => {
                return Err(EvalError::Glb {
                    reason: format!("chunk {index} is a BIN chunk; BIN must be chunk 1"),
                })
            }
            _ => {}
        }
        pos = end as usize;
        index += 1;
    }
    let json = json.ok_or_else(|| EvalError::Glb {
        reason: "there is no JSON chunk".into(),
    })?;
    Ok(Chunks { json, bin })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn glb(chunks: &[(u32, &[u8])]) -> Vec<u8> {
        let mut body = Vec::new();
        for (kind, data) in chunks {
            body.extend_from_slice(&(data.len() as u32).to_le_bytes());
            body.extend_from_slice(&kind.to_le_bytes());
            body.extend_from_slice(data);
        }
        let mut out = Vec::new();
        out.extend_from_slice(&MAGIC.to_le_bytes());
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&((body.len() + 12) as u32).to_le_bytes());
        out.extend_from_slice(&body);
        out
    }

    #[test]
    fn splits_json_and_bin_and_skips_unknown_chunks() {
        let bytes = glb(&[
            (CHUNK_JSON, b"{}  "),
            (CHUNK_BIN, &[1, 2, 3, 4]),
            (0x1234_5678, &[9; 8]),
        ]);
        let chunks = split(&bytes).unwrap();
        assert_eq!(chunks.json, b"{}  ");
        assert_eq!(chunks.bin, Some(&[1u8, 2, 3, 4][..]));
    }

    #[test]
    fn layout_errors() {
        assert!(matches!(
            split(&[0; 4]),
            Err(EvalError::TooShort { len: 4 })
        ));
        let bin_first = glb(&[(CHUNK_BIN, &[0; 4])]);
        assert!(matches!(split(&bin_first), Err(EvalError::Glb { .. })));
        let unaligned = glb(&[(CHUNK_JSON, b"{} ")]);
        assert!(matches!(split(&unaligned), Err(EvalError::Glb { .. })));
        let mut long_chunk = glb(&[(CHUNK_JSON, b"{}  ")]);
        long_chunk[12..16].copy_from_slice(&100u32.to_le_bytes());
        assert!(matches!(
            split(&long_chunk),
            Err(EvalError::Truncated { end: 120, .. })
        ));
        let mut v1 = glb(&[(CHUNK_JSON, b"{}  ")]);
        v1[4] = 1;
        assert!(matches!(
            split(&v1),
            Err(EvalError::GlbVersion { version: 1 })
        ));
        let mut trailing = glb(&[(CHUNK_JSON, b"{}  ")]);
        trailing.extend_from_slice(&[0; 4]);
        assert!(matches!(split(&trailing), Err(EvalError::Glb { .. })));
        let empty = glb(&[]);
        assert!(matches!(split(&empty), Err(EvalError::Glb { .. })));
    }
}
