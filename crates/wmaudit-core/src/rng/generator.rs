//! NumPy's `Generator` over PCG64: the 32-bit buffer of the bit generator, Lemire bounded
//! integers (`integers`) and sampling without replacement (`choice(..., replace=False)`),
//! draw for draw as NumPy 2.x makes them.

use super::pcg64::Pcg64;
use super::seed_sequence::SeedSequence;

/// The RNG identity recorded in every result computed from this generator.
pub const RNG_IDENTITY: &str = "numpy-pcg64";

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Generator {
    bits: Pcg64,
    /// NumPy keeps the high half of a 64-bit output for the next 32-bit request.
    buffered: Option<u32>,
    /// 32-bit values taken so far (a stream position, used to line up parallel parts).
    taken_u32: u64,
}

/// `(2^32 - n) % n`: raw 32-bit values whose scaled low word falls below it are rejected.
#[inline(always)]
pub fn lemire_threshold_u32(n: u64) -> u32 {
    debug_assert!((2..=u64::from(u32::MAX)).contains(&n));
    ((1u64 << 32) - n).rem_euclid(n) as u32
}

impl Generator {
    /// `np.random.default_rng(seed)`.
    pub fn from_seed(seed: u128) -> Self {
        Self::from_seed_sequence(&SeedSequence::from_u128(seed))
    }

    pub fn from_seed_sequence(seq: &SeedSequence) -> Self {
        let words = seq.generate_u64(4);
        let seed = (u128::from(words[0]) << 64) | u128::from(words[1]);
        let stream = (u128::from(words[2]) << 64) | u128::from(words[3]);
        Self { bits: Pcg64::from_seed(seed, stream), buffered: None, taken_u32: 0 }
    }

    /// 32-bit values taken since this generator was seeded (64-bit draws not counted).
    pub fn taken_u32(&self) -> u64 {
        self.taken_u32
    }

    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        self.bits.next_u64()
    }

    #[inline(always)]
    pub fn next_u32(&mut self) -> u32 {
        self.taken_u32 = self.taken_u32.wrapping_add(1);
        if let Some(high) = self.buffered.take() {
            return high;
        }
        let next = self.bits.next_u64();
        self.buffered = Some((next >> 32) as u32);
        next as u32
    }

    /// The generator as it would be after `count` further `next_u32` calls, in O(log count).
    pub fn skip_u32(&self, count: u64) -> Self {
        let mut out = self.clone();
        out.taken_u32 = out.taken_u32.wrapping_add(count);
        let mut count = count;
        if count == 0 {
            return out;
        }
        if out.buffered.take().is_some() {
            count -= 1;
        }
        out.bits.advance(u128::from(count / 2));
        if count % 2 == 1 {
            out.buffered = Some((out.bits.next_u64() >> 32) as u32);
        }
        out
    }

    /// One draw from `[0, n)` for `2 <= n < 2^32`, as `buffered_bounded_lemire_uint32`.
    #[inline(always)]
    pub fn lemire_u32(&mut self, n: u64) -> u32 {
        let mut m = u64::from(self.next_u32()) * n;
        let mut leftover = m as u32;
        if u64::from(leftover) < n {
            let threshold = lemire_threshold_u32(n);
            while leftover < threshold {
                m = u64::from(self.next_u32()) * n;
                leftover = m as u32;
            }
        }
        (m >> 32) as u32
    }

    fn lemire_u64(&mut self, rng_inclusive: u64) -> u64 {
        let n = rng_inclusive + 1;
        let mut m = u128::from(self.next_u64()) * u128::from(n);
        let mut leftover = m as u64;
        if leftover < n {
            let threshold = (u64::MAX - rng_inclusive) % n;
            while leftover < threshold {
                m = u128::from(self.next_u64()) * u128::from(n);
                leftover = m as u64;
            }
        }
        (m >> 64) as u64
    }

    /// A draw from the closed range `[0, rng_inclusive]`, as `random_bounded_uint64`.
    #[inline]
    pub fn bounded_inclusive(&mut self, rng_inclusive: u64) -> u64 {
        if rng_inclusive == 0 {
            0
        } else if rng_inclusive < u64::from(u32::MAX) {
            u64::from(self.lemire_u32(rng_inclusive + 1))
        } else if rng_inclusive == u64::from(u32::MAX) {
            u64::from(self.next_u32())
        } else if rng_inclusive == u64::MAX {
            self.next_u64()
        } else {
            self.lemire_u64(rng_inclusive)
        }
    }

    /// `integers(0, n, size=out.len())` (int64 output). `n == 0` is the caller's error; `n == 1`
    /// consumes no randomness, as in NumPy.
    pub fn integers_into(&mut self, n: u64, out: &mut [u64]) {
        assert!(n > 0, "integers: empty range");
        for slot in out.iter_mut() {
            *slot = self.bounded_inclusive(n - 1);
        }
    }

    /// `integers(0, n, size=out.len())` for `n <= 2^32`, written as 32-bit indices.
    #[inline]
    pub fn indices_into(&mut self, n: u64, out: &mut [u32]) {
        debug_assert!((1..=1u64 << 32).contains(&n));
        match n {
            1 => out.fill(0),
            n if n == 1u64 << 32 => out.iter_mut().for_each(|slot| *slot = self.next_u32()),
            n => self.lemire_fill(n, out),
        }
    }

    /// Many Lemire draws from `[0, n)`, identical to repeated `lemire_u32`.
    fn lemire_fill(&mut self, n: u64, out: &mut [u32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { self.lemire_fill_avx2(n, out) };
            return;
        }
        self.lemire_batch(out, |_| n);
    }

    /// `lemire_fill` with the eight Lemire multiplies of four PCG64 outputs done in two AVX2
    /// instructions, leaving the scalar multiplier to the PCG64 chains. Batches with a
    /// rejection (probability below 8n/2^32) take the scalar path, so the draws are the same.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn lemire_fill_avx2(&mut self, n: u64, out: &mut [u32]) {
        use std::arch::x86_64::*;
        const LANES: usize = 4;
        const BATCH: usize = 2 * LANES;
        let mut j = 0;
        while j < out.len() && self.buffered.is_some() {
            out[j] = self.lemire_u32(n);
            j += 1;
        }
        if out.len() - j >= BATCH {
            let threshold = lemire_threshold_u32(n);
            let modulus = _mm256_set1_epi64x(n as i64);
            let floor = _mm256_set1_epi32(threshold as i32);
            let (mult, plus) = self.bits.jump(LANES as u128);
            let mut lanes: [u128; LANES] = self.bits.lanes();
            let mut first = true;
            while out.len() - j >= BATCH {
                if !first {
                    for lane in lanes.iter_mut() {
                        *lane = lane.wrapping_mul(mult).wrapping_add(plus);
                    }
                }
                first = false;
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
                    for &word in &x {
                        for half in [word as u32, (word >> 32) as u32] {
                            let m = u64::from(half) * n;
                            out[j] = (m >> 32) as u32;
                            j += usize::from(m as u32 >= threshold);
                        }
                    }
                }
                self.taken_u32 = self.taken_u32.wrapping_add(BATCH as u64);
            }
            self.bits.set_state(lanes[LANES - 1]);
        }
        while j < out.len() {
            out[j] = self.lemire_u32(n);
            j += 1;
        }
    }

    /// `out[k]` drawn from `[0, modulus(k))` for every `k`, in order, identical to calling
    /// `lemire_u32(modulus(k))` for each (every modulus in `2..2^32`).
    ///
    /// The PCG64 steps form one serial chain of 128-bit multiplies, so the bulk of the work
    /// runs `LANES` interleaved chains that each jump `LANES` steps: same outputs, same
    /// order, more multiplies in flight.
    pub fn lemire_batch(&mut self, out: &mut [u32], modulus: impl Fn(usize) -> u64) {
        const LANES: usize = 4;
        const BATCH: usize = 2 * LANES;
        let mut j = 0;
        while j < out.len() && self.buffered.is_some() {
            out[j] = self.lemire_u32(modulus(j));
            j += 1;
        }
        if out.len() - j >= BATCH {
            let (mult, plus) = self.bits.jump(LANES as u128);
            let mut lanes: [u128; LANES] = self.bits.lanes();
            let mut first = true;
            while out.len() - j >= BATCH {
                if !first {
                    for lane in lanes.iter_mut() {
                        *lane = lane.wrapping_mul(mult).wrapping_add(plus);
                    }
                }
                first = false;
                for &lane in &lanes {
                    let x = Pcg64::output(lane);
                    for half in [x as u32, (x >> 32) as u32] {
                        let n = modulus(j);
                        let m = u64::from(half) * n;
                        let leftover = m as u32;
                        // Lemire accepts unless leftover < (2^32 - n) % n, which is below n;
                        // the modulo is needed only in that rare case.
                        let accept = u64::from(leftover) >= n || leftover >= lemire_threshold_u32(n);
                        // Every slot up to j + BATCH exists, so write first and keep it only
                        // when accepted.
                        out[j] = (m >> 32) as u32;
                        j += usize::from(accept);
                    }
                }
                self.taken_u32 = self.taken_u32.wrapping_add(BATCH as u64);
            }
            self.bits.set_state(lanes[LANES - 1]);
        }
        while j < out.len() {
            out[j] = self.lemire_u32(modulus(j));
            j += 1;
        }
    }
    /// `_shuffle_int(n, first, data)`: Fisher–Yates over positions `n-1` down to `first`.
    pub fn shuffle_tail(&mut self, data: &mut [i64], first: usize) {
        for i in (first..data.len()).rev() {
            let j = self.bounded_inclusive(i as u64) as usize;
            data.swap(i, j);
        }
    }

    /// `choice(population, size, replace=False)` with the default `shuffle=True`.
    pub fn choice_without_replacement(&mut self, population: u64, size: u64) -> Vec<i64> {
        assert!(size <= population, "choice: size exceeds population");
        if uses_tail_shuffle(population, size) {
            let mut idx: Vec<i64> = (0..population as i64).collect();
            let first = population.saturating_sub(size).max(1) as usize;
            self.shuffle_tail(&mut idx, first);
            idx.split_off((population - size) as usize)
        } else {
            let mut out = Vec::with_capacity(size as usize);
            let mut seen = std::collections::HashSet::with_capacity(size as usize);
            for j in (population - size)..population {
                let val = self.bounded_inclusive(j);
                let pick = if seen.insert(val) { val } else {
                    seen.insert(j);
                    j
                };
                out.push(pick as i64);
            }
            self.shuffle_tail(&mut out, 1);
            out
        }
    }
}

/// NumPy's heuristic between a tail shuffle of `arange(population)` and Floyd's algorithm
/// (cutoff 50 because `shuffle=True`).
pub fn uses_tail_shuffle(population: u64, size: u64) -> bool {
    population > 10_000 && size > population / 50
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bulk_draws_equal_one_at_a_time() {
        // Moduli near 2^31 reject about half the raw values, exercising every fallback.
        for n in [2u64, 3, 1600, 2001, (1 << 31) + 1, (1 << 32) - 1] {
            for (seed, len) in [(1u128, 0usize), (2, 7), (3, 8), (4, 9), (5, 1000), (6, 4099)] {
                let mut bulk = Generator::from_seed(seed);
                bulk.next_u32(); // start with a buffered half
                let mut one = bulk.clone();
                let mut got = vec![0u32; len];
                bulk.indices_into(n, &mut got);
                let want: Vec<u32> = (0..len).map(|_| one.lemire_u32(n)).collect();
                assert_eq!(got, want, "n {n} len {len}");
                assert_eq!(bulk, one, "n {n} len {len}");
                let mut varying = one.clone();
                let mut got = vec![0u32; len];
                varying.lemire_batch(&mut got, |k| n.saturating_sub(k as u64).max(2));
                let want: Vec<u32> = (0..len).map(|k| one.lemire_u32(n.saturating_sub(k as u64).max(2))).collect();
                assert_eq!(got, want, "varying from n {n} len {len}");
                assert_eq!(varying, one);
            }
        }
    }
}
