//! Golden values printed by NumPy 2.4 (`default_rng(seed)`), so that `cargo test` checks the
//! RNG contract without Python. The pytest suite compares against the installed NumPy at scale.

use wmaudit_core::quantile::quantiles;
use wmaudit_core::rng::{Generator, SeedSequence};

const SEEDS: [u128; 3] = [0, 12345, (1 << 64) + 7];

#[test]
fn pcg64_raw_outputs() {
    let want: [[u64; 3]; 3] = [
        [11749869230777074271, 4976686463289251617, 755828109848996024],
        [4193609425186963869, 5843160025838961886, 14708796524633321433],
        [15369362827723283325, 8934432775481249229, 13386070458085301830],
    ];
    for (seed, want) in SEEDS.iter().zip(want) {
        let mut g = Generator::from_seed(*seed);
        assert_eq!([g.next_u64(), g.next_u64(), g.next_u64()], want, "seed {seed}");
    }
}

#[test]
fn a_spawned_sequence_starts_from_its_pool() {
    // SeedSequence(5, spawn_key=(1, 2)).pool, then default_rng(that).bit_generator.random_raw(3).
    let seq = SeedSequence::from_pool([2984470531, 1452087340, 4123593820, 2620658448]);
    let mut g = Generator::from_seed_sequence(&seq);
    assert_eq!(
        [g.next_u64(), g.next_u64(), g.next_u64()],
        [15899046961126239597, 18039045171110395123, 3631125160293400918]
    );
    assert_eq!(SeedSequence::from_pool(SeedSequence::from_u128(12345).pool()), SeedSequence::from_u128(12345));
}

#[test]
fn integers_keep_the_buffered_half_between_calls() {
    // integers(0, 1600, 5), then integers(0, 7, 3), then integers(0, 2**40, 2).
    let want: [([u64; 5], [u64; 3], [u64; 2]); 3] = [
        ([1360, 1019, 817, 431, 492], [0, 0, 0], [894200084524, 1003585370534]),
        ([1118, 363, 1261, 506, 326], [5, 4, 4], [430029498621, 365932783574]),
        ([1165, 1333, 1276, 774, 1203], [5, 5, 6], [862252118866, 313894496561]),
    ];
    for (seed, (a, b, c)) in SEEDS.iter().zip(want) {
        let mut g = Generator::from_seed(*seed);
        let (mut x, mut y, mut z) = ([0u64; 5], [0u64; 3], [0u64; 2]);
        g.integers_into(1600, &mut x);
        g.integers_into(7, &mut y);
        g.integers_into(1 << 40, &mut z);
        assert_eq!((x, y, z), (a, b, c), "seed {seed}");
    }
}

#[test]
fn choice_without_replacement_floyd_then_tail_shuffle() {
    // choice(62400, 5, replace=False) (Floyd), then choice(20000, 1000, replace=False)[:4] (tail).
    let want: [([i64; 5], [i64; 4]); 3] = [
        ([39744, 31893, 16834, 19208, 53075], [10400, 4975, 1746, 17896]),
        ([43628, 14185, 12740, 49209, 19765], [10836, 19711, 13490, 2522]),
        ([51987, 45466, 49764, 46927, 30222], [7352, 6710, 7232, 5068]),
    ];
    for (seed, (a, b)) in SEEDS.iter().zip(want) {
        let mut g = Generator::from_seed(*seed);
        assert_eq!(g.choice_without_replacement(62_400, 5).unwrap(), a, "seed {seed}");
        assert_eq!(g.choice_without_replacement(20_000, 1000).unwrap()[..4], b, "seed {seed}");
    }
}

#[test]
fn linear_quantiles() {
    let got = quantiles(&[3.0, 1.0, 4.0, 1.5, 9.0, 2.6], &[0.025, 0.5, 0.975, 1.0 - 0.05 / 3.0]).unwrap();
    assert_eq!(got, vec![1.0625, 2.8, 8.375, 8.58333333333333]);
}
