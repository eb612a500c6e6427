//! Sums and means in NumPy's exact floating-point order.
//!
//! `np.add.reduce` over a contiguous float64 axis starts from the identity 0.0 and adds a
//! pairwise sum (blocks of at most 128 with eight interleaved accumulators); a reduction over a
//! non-contiguous axis adds element by element. Means divide that sum by the count.

const BLOCK: usize = 128;

/// NumPy's `pairwise_sum_DOUBLE` over `len` values read through `at`.
#[inline(always)]
fn pairwise(len: usize, at: &impl Fn(usize) -> f64, offset: usize) -> f64 {
    if len < 8 {
        let mut res = -0.0;
        for i in 0..len {
            res += at(offset + i);
        }
        res
    } else if len <= BLOCK {
        let mut r = [0.0f64; 8];
        for (k, slot) in r.iter_mut().enumerate() {
            *slot = at(offset + k);
        }
        let mut i = 8;
        while i < len - len % 8 {
            for (k, slot) in r.iter_mut().enumerate() {
                *slot += at(offset + i + k);
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < len {
            res += at(offset + i);
            i += 1;
        }
        res
    } else {
        let mut half = len / 2;
        half -= half % 8;
        pairwise(half, at, offset) + pairwise(len - half, at, offset + half)
    }
}

/// `a.sum()` for a contiguous 1-D float64 array.
pub fn sum(a: &[f64]) -> f64 {
    0.0 + pairwise(a.len(), &|i| a[i], 0)
}

/// `a.mean()` for a contiguous 1-D float64 array (NaN for an empty one, as NumPy).
pub fn mean(a: &[f64]) -> f64 {
    sum(a) / a.len() as f64
}

/// `values[idx].mean()`: the gathered array is contiguous, so the order is pairwise.
pub fn mean_gather(values: &[f64], idx: &[u32]) -> f64 {
    (0.0 + pairwise(idx.len(), &|i| values[idx[i] as usize], 0)) / idx.len() as f64
}

/// `np.where(mask != 0, a, b).mean()` without building the routed array; `mask` holds
/// `0xFF` (take `a`) or `0` (take `b`) and nothing else.
pub fn mean_select(mask: &[u8], a: &[f64], b: &[f64]) -> f64 {
    assert!(a.len() == mask.len() && b.len() == mask.len());
    debug_assert!(mask.iter().all(|&m| m == 0 || m == 0xFF));
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is present and the three slices have the same length.
        return (0.0 + unsafe { pairwise_select_avx2(mask, a, b, 0, mask.len()) }) / mask.len() as f64;
    }
    // Select bits through a mask loaded from memory: a data-dependent branch (which the
    // compiler would emit for a bool) mispredicts half the time on a random mask.
    let pick = |i: usize| {
        let take_a = mask[i] as i8 as i64 as u64;
        f64::from_bits((a[i].to_bits() & take_a) | (b[i].to_bits() & !take_a))
    };
    (0.0 + pairwise(mask.len(), &pick, 0)) / mask.len() as f64
}

/// `pairwise` over `mask[i] != 0 ? a[i] : b[i]` for `i` in `offset..offset + len`, with a
/// leaf's eight accumulators in two AVX2 registers: lane k adds exactly what scalar
/// accumulator k adds, so the sum is the same to the bit.
///
/// # Safety
/// Requires AVX2 and `mask`, `a`, `b` of equal length covering `offset + len`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pairwise_select_avx2(mask: &[u8], a: &[f64], b: &[f64], offset: usize, len: usize) -> f64 {
    use std::arch::x86_64::*;
    // The sign bit decides, as `blendv` does.
    let pick = |i: usize| if mask[i] & 0x80 != 0 { a[i] } else { b[i] };
    if len < 8 {
        let mut res = -0.0;
        for i in offset..offset + len {
            res += pick(i);
        }
        res
    } else if len <= BLOCK {
        let group = |i: usize| {
            let at = offset + i;
            let bytes = _mm_loadl_epi64(mask.as_ptr().add(at).cast());
            let take_low = _mm256_castsi256_pd(_mm256_cvtepi8_epi64(bytes));
            let take_high = _mm256_castsi256_pd(_mm256_cvtepi8_epi64(_mm_srli_si128::<4>(bytes)));
            let low =
                _mm256_blendv_pd(_mm256_loadu_pd(b.as_ptr().add(at)), _mm256_loadu_pd(a.as_ptr().add(at)), take_low);
            let high = _mm256_blendv_pd(
                _mm256_loadu_pd(b.as_ptr().add(at + 4)),
                _mm256_loadu_pd(a.as_ptr().add(at + 4)),
                take_high,
            );
            (low, high)
        };
        let (mut low, mut high) = group(0);
        let mut i = 8;
        while i < len - len % 8 {
            let (l, h) = group(i);
            low = _mm256_add_pd(low, l);
            high = _mm256_add_pd(high, h);
            i += 8;
        }
        let mut r = [0.0f64; 8];
        _mm256_storeu_pd(r.as_mut_ptr(), low);
        _mm256_storeu_pd(r.as_mut_ptr().add(4), high);
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for j in offset + i..offset + len {
            res += pick(j);
        }
        res
    } else {
        let mut half = len / 2;
        half -= half % 8;
        pairwise_select_avx2(mask, a, b, offset, half) + pairwise_select_avx2(mask, a, b, offset + half, len - half)
    }
}

/// `values[idx].mean()` accumulated element by element, as NumPy reduces a strided axis.
pub fn mean_gather_sequential(values: &[f64], idx: &[u32]) -> f64 {
    let mut acc = 0.0;
    for &i in idx {
        acc += values[i as usize];
    }
    acc / idx.len() as f64
}

/// `m.mean(axis=1)` for a C-contiguous `(rows, cols)` matrix.
pub fn mean_rows(m: &[f64], cols: usize) -> Vec<f64> {
    m.chunks_exact(cols).map(mean).collect()
}

/// `m.mean(axis=0)` for a C-contiguous `(rows, cols)` matrix. With one column NumPy sees a
/// contiguous reduction (pairwise); otherwise it accumulates row after row.
pub fn mean_columns(m: &[f64], cols: usize) -> Vec<f64> {
    let rows = m.len() / cols;
    if cols == 1 {
        return vec![mean(m)];
    }
    let mut acc = vec![0.0f64; cols];
    for row in m.chunks_exact(cols) {
        for (a, &v) in acc.iter_mut().zip(row) {
            *a += v;
        }
    }
    acc.iter_mut().for_each(|a| *a /= rows as f64);
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_start_from_positive_zero() {
        // NumPy adds the pairwise sum to the identity 0.0, so all-negative-zero sums are +0.0.
        assert_eq!(sum(&[-0.0]).to_bits(), 0.0f64.to_bits());
        assert_eq!(sum(&[-0.0; 20]).to_bits(), 0.0f64.to_bits());
        assert_eq!(sum(&[]), 0.0);
        // Eight lanes: 1e16 + 1 rounds away in lane 0, the other lanes keep their ones.
        let mut a = vec![1e16];
        a.extend(std::iter::repeat_n(1.0, 15));
        assert_eq!(sum(&a), 1e16 + 14.0);
    }

    #[test]
    fn gather_equals_materialized() {
        let values: Vec<f64> = (0..300).map(|i| (i as f64).sin() * 1e3).collect();
        let idx: Vec<u32> = (0..517).map(|i| (i * 7919 % 300) as u32).collect();
        let gathered: Vec<f64> = idx.iter().map(|&i| values[i as usize]).collect();
        assert_eq!(mean_gather(&values, &idx).to_bits(), mean(&gathered).to_bits());
    }
}
