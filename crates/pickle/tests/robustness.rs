//! Robustness of the pickle reader on damaged model files: thousands of seeded mutations of
//! both MANO fixture pickles (bit flips, random bytes, inserted and deleted runs, spliced
//! chunks, length fields set to huge or off-by-one values, truncations) must each give `Ok` or
//! `Err`, never a panic, and must never allocate more than the documented budget allows. The
//! object-array fixtures (`tests/fixtures/object_arrays/`: numpy object arrays and HaMeR's
//! `.data.pyd` pickles) get the same treatment.
//!
//! Peak heap use is measured with a counting global allocator, which is why this file holds a
//! single test: tests in one binary run on parallel threads and would share the counter.

use std::alloc::{GlobalAlloc, Layout, System};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use pickle::{Value, BUDGET_BASE_BYTES, BUDGET_PER_INPUT_BYTE};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call forwards to `System` with the caller's layout; the counters are only
// statistics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                let now = CURRENT.fetch_add(new_size - layout.size(), Ordering::Relaxed) + new_size
                    - layout.size();
                PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                CURRENT.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Mutated pickles per fixture, per mutation kind.
const CASES_PER_KIND: usize = 300;
const SEED: u64 = 0x4d41_4e4f_5049_434b;

/// SplitMix64: a tiny seeded generator, so the cases are the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Position and width of one size argument in the opcode stream: a string/bytes length, a
/// frame length, or an integer (array dimensions, dtype sizes and memo keys are integers).
#[derive(Clone, Copy)]
struct LengthField {
    at: usize,
    width: usize,
}

/// Walks the opcodes the fixtures use and returns where their size arguments are, so that
/// mutations can target the fields a hostile file would forge.
fn length_fields(data: &[u8]) -> Vec<LengthField> {
    let mut fields = Vec::new();
    let mut pos = 0;
    while pos < data.len() {
        let op = data[pos];
        pos += 1;
        let read = |at: usize, width: usize| -> usize {
            let mut b = [0u8; 8];
            b[..width].copy_from_slice(&data[at..at + width]);
            u64::from_le_bytes(b) as usize
        };
        let (width, fixed) = match op {
            b'U' | b'C' | 0x8c => (1, 0),
            b'T' | b'B' | b'X' => (4, 0),
            0x95 => (8, 0),
            b'K' => (1, usize::MAX),
            b'M' => (2, usize::MAX),
            b'J' => (4, usize::MAX),
            b'q' | b'h' | 0x80 => (0, 1),
            b'r' | b'j' => (0, 4),
            b'G' => (0, 8),
            b'c' => {
                for _ in 0..2 {
                    pos += data[pos..]
                        .iter()
                        .position(|&c| c == b'\n')
                        .expect("GLOBAL line")
                        + 1;
                }
                continue;
            }
            b'.' => break,
            _ => (0, 0),
        };
        if width > 0 {
            let n = read(pos, width);
            fields.push(LengthField { at: pos, width });
            // FRAME's length covers the following opcodes, integers have no payload, the
            // others are followed by `n` bytes.
            pos += width
                + if op == 0x95 || fixed == usize::MAX {
                    0
                } else {
                    n
                };
        } else {
            pos += fixed;
        }
    }
    fields
}

fn mutate(
    rng: &mut Rng,
    kind: usize,
    data: &[u8],
    other: &[u8],
    fields: &[LengthField],
) -> Vec<u8> {
    let mut out = data.to_vec();
    let len = out.len();
    match kind {
        // A few flipped bits.
        0 => {
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(len);
                out[at] ^= 1 << rng.below(8);
            }
        }
        // A few random bytes.
        1 => {
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(len);
                out[at] = rng.next() as u8;
            }
        }
        // Random bytes inserted.
        2 => {
            let at = rng.below(len);
            let n = 1 + rng.below(8);
            let bytes: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
            out.splice(at..at, bytes);
        }
        // A run deleted.
        3 => {
            let at = rng.below(len);
            let n = (1 + rng.below(16)).min(len - at);
            out.drain(at..at + n);
        }
        // A chunk of this or the other fixture spliced in over another place.
        4 => {
            let source = if rng.below(2) == 0 { data } else { other };
            let from = rng.below(source.len());
            let n = (1 + rng.below(64)).min(source.len() - from);
            let at = rng.below(len);
            let end = (at + n).min(len);
            out.splice(at..end, source[from..from + n].iter().copied());
        }
        // A length field forged: huge, off by one, zero, or the file size.
        5 => {
            let f = fields[rng.below(fields.len())];
            let current = {
                let mut b = [0u8; 8];
                b[..f.width].copy_from_slice(&out[f.at..f.at + f.width]);
                u64::from_le_bytes(b)
            };
            let value = match rng.below(7) {
                0 => u64::MAX,
                1 => 0x7fff_ffff,
                2 => 0x8000_0000,
                3 => current.wrapping_add(1),
                4 => current.wrapping_sub(1),
                5 => 0,
                _ => len as u64,
            };
            out[f.at..f.at + f.width].copy_from_slice(&value.to_le_bytes()[..f.width]);
        }
        // Truncated anywhere.
        _ => out.truncate(rng.below(len)),
    }
    out
}

/// Touches every array and sparse matrix the way a loader would.
fn consume(value: &Value) {
    match value {
        Value::Array(a) => {
            assert_eq!(a.to_f64().len(), a.len());
            let _ = a.to_i64();
        }
        // The file does not bound `rows`, so only modest matrices are densified.
        Value::Sparse(m) if m.shape.0.saturating_mul(m.shape.1) <= 1 << 22 => {
            assert_eq!(m.to_dense_row_major().len(), m.shape.0 * m.shape.1);
        }
        Value::Tuple(items) | Value::List(items) | Value::Set(items) => {
            items.iter().for_each(consume)
        }
        Value::ObjectArray(a) => {
            assert_eq!(a.items.len(), a.shape.iter().product::<usize>());
            a.items.iter().for_each(consume)
        }
        Value::Dict(pairs) => pairs.iter().for_each(|(k, v)| {
            consume(k);
            consume(v);
        }),
        _ => {}
    }
}

/// Parses `bytes` and returns (succeeded, peak heap bytes allocated during the parse).
fn parse_measured(bytes: &[u8], label: &str) -> (bool, usize) {
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let result = catch_unwind(AssertUnwindSafe(|| pickle::parse(bytes)));
    let peak = PEAK.load(Ordering::Relaxed) - base;
    let result = result.unwrap_or_else(|_| panic!("parse panicked on {label}"));
    let ok = result.is_ok();
    if let Ok(value) = &result {
        catch_unwind(AssertUnwindSafe(|| consume(value)))
            .unwrap_or_else(|_| panic!("consuming the value of {label} panicked"));
    }
    (ok, peak)
}

fn fixture(name: &str) -> Vec<u8> {
    read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures/mano")
            .join(name),
    )
}

fn object_array_fixture(name: &str) -> Vec<u8> {
    read(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/object_arrays")
            .join(name),
    )
}

fn read(path: PathBuf) -> Vec<u8> {
    std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// Mutated pickles per object-array fixture, per mutation kind.
const OBJECT_CASES_PER_KIND: usize = 100;

#[test]
fn mutated_and_truncated_fixture_pickles_never_panic_or_overallocate() {
    let files = [
        fixture("synth_MANO_RIGHT_py2style.pkl"),
        fixture("synth_MANO_RIGHT_clean.pkl"),
    ];
    // The allocation bound the reader guarantees: twice its charged budget, for growth slack in
    // vectors and hash tables.
    let bound = |len: usize| 2 * (BUDGET_PER_INPUT_BYTE * len + BUDGET_BASE_BYTES);

    for (i, data) in files.iter().enumerate() {
        // Intact files: one payload copy (arrays share it) plus bookkeeping.
        let (ok, peak) = parse_measured(data, "the intact fixture");
        assert!(ok, "fixture {i} must parse");
        assert!(
            peak <= 2 * data.len() + (1 << 20),
            "fixture {i}: peak {peak} bytes for {} input bytes",
            data.len()
        );
    }

    let mut rng = Rng(SEED);
    let mut total = 0;
    let mut parsed_ok = 0;
    let mut worst_ratio = 0.0f64;
    for (i, data) in files.iter().enumerate() {
        let other = &files[1 - i];
        let fields = length_fields(data);
        assert!(
            fields.len() > 100,
            "fixture {i}: found only {} size fields",
            fields.len()
        );
        for kind in 0..7 {
            for case in 0..CASES_PER_KIND {
                let bytes = mutate(&mut rng, kind, data, other, &fields);
                let label = format!("fixture {i}, mutation kind {kind}, case {case}");
                let (ok, peak) = parse_measured(&bytes, &label);
                assert!(
                    peak <= bound(bytes.len()),
                    "{label}: peak {peak} bytes for {} input bytes",
                    bytes.len()
                );
                // Damaged model files in practice stay near one copy of the input.
                assert!(
                    peak <= 3 * bytes.len() + (1 << 20),
                    "{label}: peak {peak} bytes for {} input bytes",
                    bytes.len()
                );
                worst_ratio = worst_ratio.max(peak as f64 / bytes.len().max(1) as f64);
                total += 1;
                parsed_ok += usize::from(ok);
            }
        }
        // Every size field set to its maximum in turn.
        for f in &fields {
            let mut bytes = data.clone();
            let max = u64::MAX.to_le_bytes();
            bytes[f.at..f.at + f.width].copy_from_slice(&max[..f.width]);
            let (_, peak) = parse_measured(
                &bytes,
                &format!("fixture {i}, length at {} set to max", f.at),
            );
            assert!(peak <= bound(bytes.len()));
            total += 1;
        }
    }
    // Most random damage must be caught (a flip inside array data still parses, and should).
    assert!(total >= 4000, "only {total} cases");
    assert!(
        parsed_ok > 0 && parsed_ok < total,
        "{parsed_ok} of {total} parsed"
    );
    println!(
        "{total} mutated pickles, {parsed_ok} parsed, worst peak/input ratio {worst_ratio:.2}"
    );

    // The object-array fixtures: small files, so the budget's base term dominates the bound.
    let files = [
        object_array_fixture("mixed_p2.pkl"),
        object_array_fixture("mixed_p4.pkl"),
        object_array_fixture("hamer_s0_000.data.pyd"),
        object_array_fixture("hamer_s0_001.data.pyd"),
    ];
    let (mut total, mut parsed_ok) = (0, 0);
    for (i, data) in files.iter().enumerate() {
        let (ok, _) = parse_measured(data, "an intact object-array fixture");
        assert!(ok, "object-array fixture {i} must parse");
        let other = &files[(i + 1) % files.len()];
        let fields = length_fields(data);
        assert!(
            fields.len() > 10,
            "object-array fixture {i}: {} size fields",
            fields.len()
        );
        for kind in 0..7 {
            for case in 0..OBJECT_CASES_PER_KIND {
                let bytes = mutate(&mut rng, kind, data, other, &fields);
                let label = format!("object-array fixture {i}, mutation kind {kind}, case {case}");
                let (ok, peak) = parse_measured(&bytes, &label);
                assert!(
                    peak <= bound(bytes.len()),
                    "{label}: peak {peak} bytes for {} input bytes",
                    bytes.len()
                );
                total += 1;
                parsed_ok += usize::from(ok);
            }
        }
    }
    assert!(
        parsed_ok > 0 && parsed_ok < total,
        "object-array fixtures: {parsed_ok} of {total} parsed"
    );
    println!("{total} mutated object-array pickles, {parsed_ok} parsed");
}
