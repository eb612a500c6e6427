//! PCG64 (XSL-RR 128/64) exactly as NumPy's `PCG64` bit generator steps and outputs it.

const MULTIPLIER: u128 = (0x2360_ED05_1FC6_5DA4 << 64) | 0x4385_DF64_9FCC_F645;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pcg64 {
    state: u128,
    increment: u128,
}

impl Pcg64 {
    /// NumPy's `pcg64_set_seed`: `seed` and `stream` are the 128-bit values assembled from
    /// the SeedSequence words (high word first).
    pub fn from_seed(seed: u128, stream: u128) -> Self {
        let mut rng = Self { state: 0, increment: (stream << 1) | 1 };
        rng.step();
        rng.state = rng.state.wrapping_add(seed);
        rng.step();
        rng
    }

    #[inline(always)]
    fn step(&mut self) {
        self.state = self.state.wrapping_mul(MULTIPLIER).wrapping_add(self.increment);
    }

    /// XSL-RR output of a state (the state after the step that produced it).
    #[inline(always)]
    pub fn output(state: u128) -> u64 {
        let rot = (state >> 122) as u32;
        (((state >> 64) as u64) ^ (state as u64)).rotate_right(rot)
    }

    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        self.step();
        Self::output(self.state)
    }

    /// Multiplier and increment of `delta` steps at once (Brown's LCG skip-ahead, as
    /// `pcg64_advance`): `state' = mult * state + plus`.
    pub fn jump(&self, mut delta: u128) -> (u128, u128) {
        let mut acc_mult: u128 = 1;
        let mut acc_plus: u128 = 0;
        let mut cur_mult = MULTIPLIER;
        let mut cur_plus = self.increment;
        while delta > 0 {
            if delta & 1 == 1 {
                acc_mult = acc_mult.wrapping_mul(cur_mult);
                acc_plus = acc_plus.wrapping_mul(cur_mult).wrapping_add(cur_plus);
            }
            cur_plus = cur_mult.wrapping_add(1).wrapping_mul(cur_plus);
            cur_mult = cur_mult.wrapping_mul(cur_mult);
            delta >>= 1;
        }
        (acc_mult, acc_plus)
    }

    /// Jump `delta` outputs ahead in O(log delta).
    pub fn advance(&mut self, delta: u128) {
        let (mult, plus) = self.jump(delta);
        self.state = mult.wrapping_mul(self.state).wrapping_add(plus);
    }

    /// States after each of the next `N` steps, for generating `N` outputs in parallel
    /// dependency chains (each chain then jumps `N` steps at a time).
    #[inline]
    pub fn lanes<const N: usize>(&self) -> [u128; N] {
        let mut walker = *self;
        std::array::from_fn(|_| {
            walker.step();
            walker.state
        })
    }

    pub(crate) fn set_state(&mut self, state: u128) {
        self.state = state;
    }

    pub fn state(&self) -> (u128, u128) {
        (self.state, self.increment)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advance_matches_stepping() {
        let base = Pcg64::from_seed(0x1234_5678_9abc_def0_1122_3344_5566_7788, 0xdead_beef);
        for delta in [0u128, 1, 2, 3, 17, 1000, 4097] {
            let mut stepped = base;
            for _ in 0..delta {
                stepped.next_u64();
            }
            let mut jumped = base;
            jumped.advance(delta);
            assert_eq!(stepped, jumped, "delta {delta}");
        }
    }
}
