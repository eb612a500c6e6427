//! Bulk Lemire kernels: many draws from one PCG64 stream, identical to drawing them one at a
//! time. Each consumes whole 64-bit outputs (two 32-bit halves, low first) while at least one
//! batch of room is left in `out`, and returns `(written, halves_taken)`; the caller handles a
//! buffered half before and the last few draws after.
//!
//! One PCG64 stream is a serial chain of 128-bit multiplies. Every kernel runs several
//! interleaved chains that each jump as many steps as there are chains: the same outputs in
//! the same order, with more multiplies in flight. A batch containing a Lemire rejection
//! (probability below batch × n / 2^32) is redone in scalar code.

use super::generator::lemire_threshold_u32;
use super::pcg64::Pcg64;

/// Draw `half` under modulus `n` into `out[j]`, advancing `j` only when Lemire accepts.
/// Every slot up to `j + remaining halves of the batch` exists, so writing first is safe.
#[inline(always)]
fn accept_into(out: &mut [u32], j: &mut usize, half: u32, n: u64) {
    let m = u64::from(half) * n;
    let leftover = m as u32;
    // Lemire accepts unless leftover < (2^32 - n) % n, which is below n; the modulo is
    // needed only in that rare case.
    let accept = u64::from(leftover) >= n || leftover >= lemire_threshold_u32(n);
    out[*j] = (m >> 32) as u32;
    *j += usize::from(accept);
}

/// Portable kernel, any modulus per output position: `out[k]` from `[0, modulus(k))`.
pub(super) fn scalar(bits: &mut Pcg64, out: &mut [u32], modulus: impl Fn(usize) -> u64) -> (usize, u64) {
    const LANES: usize = 4;
    const BATCH: usize = 2 * LANES;
    let (mut j, mut taken) = (0, 0);
    if out.len() < BATCH {
        return (0, 0);
    }
    let (mult, plus) = bits.jump(LANES as u128);
    let mut lanes: [u128; LANES] = bits.lanes();
    loop {
        for &lane in &lanes {
            let x = Pcg64::output(lane);
            let n = modulus(j);
            accept_into(out, &mut j, x as u32, n);
            let n = modulus(j);
            accept_into(out, &mut j, (x >> 32) as u32, n);
        }
        taken += BATCH as u64;
        if out.len() - j < BATCH {
            break;
        }
        for lane in lanes.iter_mut() {
            *lane = lane.wrapping_mul(mult).wrapping_add(plus);
        }
    }
    bits.set_state(lanes[LANES - 1]);
    (j, taken)
}

/// Redo one batch of raw outputs in scalar code (some half in it was rejected).
#[inline(never)]
fn batch_with_rejection(out: &mut [u32], j: &mut usize, raw: &[u64], n: u64) {
    for &word in raw {
        accept_into(out, j, word as u32, n);
        accept_into(out, j, (word >> 32) as u32, n);
    }
}

/// Constant modulus; the Lemire multiplies of four outputs are two AVX2 `vpmuludq`, leaving
/// the scalar multiplier to the four PCG64 chains.
///
/// # Safety
/// Requires AVX2; `2 <= n < 2^32`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn avx2(bits: &mut Pcg64, n: u64, out: &mut [u32]) -> (usize, u64) {
    use std::arch::x86_64::*;
    const LANES: usize = 4;
    const BATCH: usize = 2 * LANES;
    let (mut j, mut taken) = (0, 0);
    if out.len() < BATCH {
        return (0, 0);
    }
    let modulus = _mm256_set1_epi64x(n as i64);
    let floor = _mm256_set1_epi32(lemire_threshold_u32(n) as i32);
    let (mult, plus) = bits.jump(LANES as u128);
    let mut lanes: [u128; LANES] = bits.lanes();
    loop {
        let x: [u64; LANES] = std::array::from_fn(|k| Pcg64::output(lanes[k]));
        let raw = _mm256_set_epi64x(x[3] as i64, x[2] as i64, x[1] as i64, x[0] as i64);
        // 64-bit products of the low and of the high 32-bit halves with n.
        let low = _mm256_mul_epu32(raw, modulus);
        let high = _mm256_mul_epu32(_mm256_srli_epi64::<32>(raw), modulus);
        // 32-bit lanes in stream order: low half of output 0, high half of output 0, ...
        let values = _mm256_blend_epi32::<0b1010_1010>(_mm256_srli_epi64::<32>(low), high);
        let leftovers = _mm256_blend_epi32::<0b1010_1010>(low, _mm256_slli_epi64::<32>(high));
        let accepted = _mm256_cmpeq_epi32(_mm256_max_epu32(leftovers, floor), leftovers);
        if _mm256_movemask_epi8(accepted) == -1 {
            _mm256_storeu_si256(out.as_mut_ptr().add(j).cast(), values);
            j += BATCH;
        } else {
            batch_with_rejection(out, &mut j, &x, n);
        }
        taken += BATCH as u64;
        if out.len() - j < BATCH {
            break;
        }
        for lane in lanes.iter_mut() {
            *lane = lane.wrapping_mul(mult).wrapping_add(plus);
        }
    }
    bits.set_state(lanes[LANES - 1]);
    (j, taken)
}

const MASK52: u64 = (1 << 52) - 1;

/// A 128-bit value as three little-endian limbs of 52, 52 and 24 bits.
fn limbs(v: u128) -> [u64; 3] {
    [(v as u64) & MASK52, ((v >> 52) as u64) & MASK52, (v >> 104) as u64]
}

/// Constant modulus, sixteen PCG64 chains in two AVX-512 registers: the 128-bit multiply of
/// each step is nine 52-bit IFMA products per register (terms of weight 2^128 and above
/// dropped), so neither the PCG64 step nor Lemire needs the scalar multiplier.
///
/// # Safety
/// Requires AVX-512F and AVX-512 IFMA; `2 <= n < 2^32`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512ifma")]
pub(super) unsafe fn avx512_ifma(bits: &mut Pcg64, n: u64, out: &mut [u32]) -> (usize, u64) {
    use std::arch::x86_64::*;
    const CHAINS: usize = 16;
    const BATCH: usize = 2 * CHAINS;
    let (mut j, mut taken) = (0, 0);
    if out.len() < BATCH {
        return (0, 0);
    }
    let (mult, plus) = bits.jump(CHAINS as u128);
    let [m0, m1, m2] = limbs(mult).map(|l| _mm512_set1_epi64(l as i64));
    let [c0, c1, c2] = limbs(plus).map(|l| _mm512_set1_epi64(l as i64));
    let mask52 = _mm512_set1_epi64(MASK52 as i64);
    let mask24 = _mm512_set1_epi64((1 << 24) - 1);
    let modulus = _mm512_set1_epi64(n as i64);
    let floor = _mm512_set1_epi32(lemire_threshold_u32(n) as i32);

    let start: [u128; CHAINS] = bits.lanes();
    let load = |chains: &[u128]| {
        let l: Vec<[u64; 3]> = chains.iter().map(|&s| limbs(s)).collect();
        let limb = |k: usize| _mm512_loadu_si512(std::array::from_fn::<u64, 8, _>(|c| l[c][k]).as_ptr().cast());
        [limb(0), limb(1), limb(2)]
    };
    let mut state = [load(&start[..8]), load(&start[8..])];

    let step = |[s0, s1, s2]: [__m512i; 3]| {
        let t0 = _mm512_madd52lo_epu64(c0, s0, m0);
        let mut t1 = _mm512_madd52hi_epu64(c1, s0, m0);
        t1 = _mm512_madd52lo_epu64(t1, s0, m1);
        t1 = _mm512_madd52lo_epu64(t1, s1, m0);
        let mut t2 = _mm512_madd52hi_epu64(c2, s0, m1);
        let mut u2 = _mm512_madd52hi_epu64(_mm512_setzero_si512(), s1, m0);
        t2 = _mm512_madd52lo_epu64(t2, s0, m2);
        u2 = _mm512_madd52lo_epu64(u2, s1, m1);
        t2 = _mm512_madd52lo_epu64(t2, s2, m0);
        let t1 = _mm512_add_epi64(t1, _mm512_srli_epi64::<52>(t0));
        let t2 = _mm512_add_epi64(_mm512_add_epi64(t2, u2), _mm512_srli_epi64::<52>(t1));
        [_mm512_and_si512(t0, mask52), _mm512_and_si512(t1, mask52), _mm512_and_si512(t2, mask24)]
    };
    // XSL-RR: (high 64 bits ^ low 64 bits) rotated right by the top six bits.
    let output = |[s0, s1, s2]: [__m512i; 3]| {
        let low = _mm512_or_si512(s0, _mm512_slli_epi64::<52>(s1));
        let high = _mm512_or_si512(_mm512_srli_epi64::<12>(s1), _mm512_slli_epi64::<40>(s2));
        _mm512_rorv_epi64(_mm512_xor_si512(high, low), _mm512_srli_epi64::<18>(s2))
    };
    loop {
        for s in &state {
            let raw = output(*s);
            let low = _mm512_mul_epu32(raw, modulus);
            let high = _mm512_mul_epu32(_mm512_srli_epi64::<32>(raw), modulus);
            let values = _mm512_mask_blend_epi32(0xAAAA, _mm512_srli_epi64::<32>(low), high);
            let leftovers = _mm512_mask_blend_epi32(0xAAAA, low, _mm512_slli_epi64::<32>(high));
            if _mm512_cmpge_epu32_mask(leftovers, floor) == 0xFFFF {
                _mm512_storeu_si512(out.as_mut_ptr().add(j).cast(), values);
                j += CHAINS;
            } else {
                let mut x = [0u64; 8];
                _mm512_storeu_si512(x.as_mut_ptr().cast(), raw);
                batch_with_rejection(out, &mut j, &x, n);
            }
        }
        taken += BATCH as u64;
        if out.len() - j < BATCH {
            break;
        }
        state = [step(state[0]), step(state[1])];
    }
    let mut last = [[0u64; 8]; 3];
    for (k, limb) in state[1].iter().enumerate() {
        _mm512_storeu_si512(last[k].as_mut_ptr().cast(), *limb);
    }
    bits.set_state(u128::from(last[0][7]) | (u128::from(last[1][7]) << 52) | (u128::from(last[2][7]) << 104));
    (j, taken)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Generator;

    /// Every kernel this CPU can run, against one-at-a-time draws from the same state.
    #[test]
    fn kernels_equal_one_at_a_time() {
        type Kernel = fn(&mut Pcg64, u64, &mut [u32]) -> (usize, u64);
        let mut kernels: Vec<(&str, Kernel)> = vec![("scalar", |b, n, o| scalar(b, o, |_| n))];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                kernels.push(("avx2", |b, n, o| unsafe { avx2(b, n, o) }));
            }
            if std::arch::is_x86_feature_detected!("avx512ifma") && std::arch::is_x86_feature_detected!("avx512f") {
                kernels.push(("avx512_ifma", |b, n, o| unsafe { avx512_ifma(b, n, o) }));
            }
        }
        for (name, kernel) in kernels {
            for n in [2u64, 3, 1600, 2001, (1 << 31) + 1, (1 << 32) - 1] {
                for len in [0usize, 7, 8, 31, 32, 33, 1000, 4099] {
                    let seed = Generator::from_seed(len as u128 * 31 + n as u128);
                    let mut bits = seed.bits();
                    let mut got = vec![0u32; len];
                    let (written, _) = kernel(&mut bits, n, &mut got);
                    assert!(len - written < 64, "{name} left {} of {len}", len - written);
                    // Finish one at a time from where the kernel left the stream.
                    let mut rest = Generator::from_bits(bits);
                    for slot in &mut got[written..] {
                        *slot = rest.lemire_u32(n);
                    }
                    let mut one = seed.clone();
                    let want: Vec<u32> = (0..len).map(|_| one.lemire_u32(n)).collect();
                    assert_eq!(got, want, "{name} n {n} len {len}");
                    assert_eq!(rest.next_u64(), one.next_u64(), "{name} n {n} len {len}: stream after");
                }
            }
        }
    }
}
