//! cargo-fuzz target for `pickle::parse` (the reader behind `mano::pickle`): any input must give
//! `Ok` or `Err`, never a panic, an out-of-bounds access or an allocation the budget does not
//! allow; whatever is returned must also survive the array and sparse conversions.
//!
//! The `pickle` crate depends only on `std` and `thiserror`, so the target builds it alone
//! instead of the whole `mano` crate (faer, rayon, ...), which keeps the instrumented build
//! small.
//!
//! ```text
//! cargo +nightly fuzz run pickle_parse -- -max_total_time=300 -rss_limit_mb=2048
//! ```
#![no_main]

use libfuzzer_sys::fuzz_target;

/// Densifies only matrices of at most this many entries (the file does not bound `rows`).
const MAX_DENSE: usize = 1 << 22;

fn walk(value: &pickle::Value, depth: usize) {
    assert!(
        depth <= pickle::MAX_DEPTH + 1,
        "tree deeper than the documented limit"
    );
    let _ = value.type_name();
    let _ = value.get("x");
    match value {
        pickle::Value::Array(a) => {
            let values = a.to_f64();
            assert_eq!(values.len(), a.len());
            assert_eq!(a.len(), a.shape.iter().product::<usize>());
            if let Ok(ints) = a.to_i64() {
                assert_eq!(ints.len(), a.len());
            }
        }
        pickle::Value::ObjectArray(o) => {
            assert_eq!(o.items.len(), o.shape.iter().product::<usize>());
            o.items.iter().for_each(|v| walk(v, depth + 1));
        }
        pickle::Value::Sparse(m) => {
            let (rows, cols) = m.shape;
            if rows.saturating_mul(cols) <= MAX_DENSE {
                let dense = m.to_dense_row_major();
                assert_eq!(dense.len(), rows * cols);
            }
        }
        pickle::Value::Tuple(items) | pickle::Value::List(items) | pickle::Value::Set(items) => {
            items.iter().for_each(|v| walk(v, depth + 1));
        }
        pickle::Value::Dict(pairs) => {
            for (k, v) in pairs {
                walk(k, depth + 1);
                walk(v, depth + 1);
            }
        }
        _ => {}
    }
}

fuzz_target!(|data: &[u8]| {
    if let Ok(value) = pickle::parse(data) {
        walk(&value, 0);
    }
});
