//! 4x4 matrices and quaternions in `f64`, as the specification's "Transformations" section uses
//! them.
//!
//! Matrices are row-major `[[f64; 4]; 4]` (`m[row][column]`) and act on column vectors: a point `p`
//! maps to `m · [p; 1]`. glTF stores matrices column-major; [`from_column_major`] converts.

/// A row-major 4x4 matrix acting on column vectors.
pub type Mat4 = [[f64; 4]; 4];

/// The identity matrix.
pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// The product `a · b`.
pub fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut out = [[0.0; 4]; 4];
    for r in 0..4 {
        for c in 0..4 {
            out[r][c] = (0..4).map(|k| a[r][k] * b[k][c]).sum();
        }
    }
    out
}

/// `m · v` for a homogeneous 4-vector `v`.
pub fn mul_vec4(m: &Mat4, v: [f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for r in 0..4 {
        out[r] = (0..4).map(|k| m[r][k] * v[k]).sum();
    }
    out
}

/// The first three components of `m · [p; 1]`.
pub fn transform_point(m: &Mat4, p: [f64; 3]) -> [f64; 3] {
    let v = mul_vec4(m, [p[0], p[1], p[2], 1.0]);
    [v[0], v[1], v[2]]
}

/// A matrix from 16 values stored column-major, as glTF's `node.matrix` and `MAT4` accessors store
/// them.
pub fn from_column_major(values: &[f64; 16]) -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for c in 0..4 {
        for r in 0..4 {
            m[r][c] = values[c * 4 + r];
        }
    }
    m
}

/// The rotation matrix of the quaternion `q = (x, y, z, w)` (`w` the scalar part).
///
/// The quaternion is used as given: glTF requires node rotations to be unit quaternions, and for a
/// unit quaternion this is the rotation it represents.
pub fn rotation(q: [f64; 4]) -> Mat4 {
    let [x, y, z, w] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
            0.0,
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
            0.0,
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
            0.0,
        ],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// The local transform `T · R · S` of a node's translation, rotation (unit quaternion `x, y, z, w`)
/// and scale, as the specification's "Transformations" section composes them.
pub fn from_trs(translation: [f64; 3], rotation_xyzw: [f64; 4], scale: [f64; 3]) -> Mat4 {
    let mut m = rotation(rotation_xyzw);
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] *= scale[c];
        }
        m[r][3] = translation[r];
    }
    m
}

/// The inverse of a general 4x4 matrix by Gauss-Jordan elimination with partial pivoting, or `None`
/// when `m` is singular (a pivot smaller than `1e-12` times the largest entry of `m`) or not
/// finite.
pub fn inverse(m: &Mat4) -> Option<Mat4> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let scale = m.iter().flatten().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    if scale == 0.0 {
        return None;
    }
    let tolerance = 1e-12 * scale;
    let mut a = *m;
    let mut inv = IDENTITY;
    for col in 0..4 {
        let pivot_row = (col..4).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot_row][col].abs() <= tolerance {
            return None;
        }
        a.swap(col, pivot_row);
        inv.swap(col, pivot_row);
        let pivot = a[col][col];
        for k in 0..4 {
            a[col][k] /= pivot;
            inv[col][k] /= pivot;
        }
        for row in 0..4 {
            if row != col {
                let factor = a[row][col];
                if factor != 0.0 {
                    for k in 0..4 {
                        a[row][k] -= factor * a[col][k];
                        inv[row][k] -= factor * inv[col][k];
                    }
                }
            }
        }
    }
    Some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(a: &Mat4, b: &Mat4, tol: f64) {
        for r in 0..4 {
            for c in 0..4 {
                assert!(
                    (a[r][c] - b[r][c]).abs() <= tol,
                    "[{r}][{c}]: {} vs {}",
                    a[r][c],
                    b[r][c]
                );
            }
        }
    }

    #[test]
    fn column_major_is_transposed_into_rows() {
        let v: [f64; 16] = std::array::from_fn(|i| i as f64);
        let m = from_column_major(&v);
        assert_eq!(m[0], [0.0, 4.0, 8.0, 12.0]);
        assert_eq!(m[3], [3.0, 7.0, 11.0, 15.0]);
    }

    #[test]
    fn trs_is_translation_times_rotation_times_scale() {
        // 90 degrees about z: (x, y, z) -> (-y, x, z); scale 2, 3, 4 first, then translate.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let m = from_trs([1.0, 2.0, 3.0], [0.0, 0.0, h, h], [2.0, 3.0, 4.0]);
        let p = transform_point(&m, [1.0, 1.0, 1.0]);
        let expected = [1.0 - 3.0, 2.0 + 2.0, 3.0 + 4.0];
        for k in 0..3 {
            assert!((p[k] - expected[k]).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn inverse_of_a_general_matrix() {
        let m = [
            [2.0, 1.0, 0.0, 3.0],
            [0.0, 1.0, 4.0, -1.0],
            [1.0, 0.0, 1.0, 2.0],
            [0.5, -3.0, 0.0, 1.0],
        ];
        let inv = inverse(&m).expect("invertible");
        assert_close(&mul(&m, &inv), &IDENTITY, 1e-12);
        assert_close(&mul(&inv, &m), &IDENTITY, 1e-12);
    }

    #[test]
    fn inverse_needs_a_pivot_swap() {
        let m = [
            [0.0, 1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let inv = inverse(&m).expect("a permutation is invertible");
        assert_close(&inv, &m, 0.0);
    }

    #[test]
    fn singular_and_non_finite_matrices_have_no_inverse() {
        let mut m = IDENTITY;
        m[2][2] = 0.0;
        assert!(inverse(&m).is_none());
        assert!(inverse(&[[0.0; 4]; 4]).is_none());
        m[2][2] = f64::NAN;
        assert!(inverse(&m).is_none());
        let rank3 = [
            [1.0, 2.0, 3.0, 0.0],
            [2.0, 4.0, 6.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        assert!(inverse(&rank3).is_none());
    }
}
