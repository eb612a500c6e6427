//! NumPy's `Generator` over PCG64: the 32-bit buffer of the bit generator, Lemire bounded
//! integers (`integers`) and sampling without replacement (`choice(..., replace=False)`),
//! draw for draw as NumPy 2.x makes them.

use super::kernels;
use super::pcg64::Pcg64;
use super::seed_sequence::SeedSequence;
use crate::error::{reserve, OutOfMemory};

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

    /// The bit generator (for tests of the bulk kernels).
    #[cfg(test)]
    pub(crate) fn bits(&self) -> Pcg64 {
        self.bits
    }

    #[cfg(test)]
    pub(crate) fn from_bits(bits: Pcg64) -> Self {
        Self { bits, buffered: None, taken_u32: 0 }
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

    /// Many Lemire draws from `[0, n)`, identical to repeated `lemire_u32`, through the
    /// fastest bulk kernel this CPU has.
    fn lemire_fill(&mut self, n: u64, out: &mut [u32]) {
        self.bulk(
            out,
            |_| n,
            |bits, out, _| {
                #[cfg(target_arch = "x86_64")]
                {
                    if std::arch::is_x86_feature_detected!("avx512ifma")
                        && std::arch::is_x86_feature_detected!("avx512f")
                    {
                        // SAFETY: the CPU has AVX-512F and IFMA (checked); 2 <= n < 2^32 here.
                        return unsafe { kernels::avx512_ifma(bits, n, out) };
                    }
                    if std::arch::is_x86_feature_detected!("avx2") {
                        // SAFETY: the CPU has AVX2 (checked); 2 <= n < 2^32 here.
                        return unsafe { kernels::avx2(bits, n, out) };
                    }
                }
                kernels::scalar(bits, out, |_| n)
            },
        );
    }

    /// `out[k]` drawn from `[0, modulus(k))` for every `k`, in order, identical to calling
    /// `lemire_u32(modulus(k))` for each (every modulus in `2..2^32`).
    pub fn lemire_batch(&mut self, out: &mut [u32], modulus: impl Fn(usize) -> u64) {
        self.bulk(out, &modulus, |bits, out, offset| kernels::scalar(bits, out, |k| modulus(offset + k)));
    }

    /// A buffered half first, then `kernel` on whole outputs, then the last draws one by one.
    /// `modulus(k)` is the modulus of `out[k]`; the kernel gets the slice after the buffered
    /// prefix and that prefix's length.
    fn bulk(
        &mut self,
        out: &mut [u32],
        modulus: impl Fn(usize) -> u64,
        kernel: impl FnOnce(&mut Pcg64, &mut [u32], usize) -> (usize, u64),
    ) {
        let mut j = 0;
        while j < out.len() && self.buffered.is_some() {
            out[j] = self.lemire_u32(modulus(j));
            j += 1;
        }
        let (written, taken) = kernel(&mut self.bits, &mut out[j..], j);
        self.taken_u32 = self.taken_u32.wrapping_add(taken);
        j += written;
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
    pub fn choice_without_replacement(&mut self, population: u64, size: u64) -> Result<Vec<i64>, OutOfMemory> {
        assert!(size <= population, "choice: size exceeds population");
        let len = |count: u64| usize::try_from(count).unwrap_or(usize::MAX);
        if uses_tail_shuffle(population, size) {
            let mut idx = reserve("population", len(population), "the shuffled population")?;
            idx.extend(0..population as i64);
            let first = population.saturating_sub(size).max(1) as usize;
            self.shuffle_tail(&mut idx, first);
            idx.drain(..(population - size) as usize);
            Ok(idx)
        } else {
            let mut out = reserve("size", len(size), "the sample")?;
            let mut seen = std::collections::HashSet::new();
            seen.try_reserve(len(size)).map_err(|_| OutOfMemory::of::<u64>("size", len(size), "the sampled set"))?;
            for j in (population - size)..population {
                let val = self.bounded_inclusive(j);
                let pick = if seen.insert(val) {
                    val
                } else {
                    seen.insert(j);
                    j
                };
                out.push(pick as i64);
            }
            self.shuffle_tail(&mut out, 1);
            Ok(out)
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
