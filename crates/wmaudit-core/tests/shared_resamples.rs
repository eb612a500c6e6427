//! Several arrays bootstrapped on one draw of resamples equal each array's own bootstrap.

use wmaudit_core::bootstrap::{clustered, clustered_many, ArrayView, Levels};
use wmaudit_core::rng::SeedSequence;

fn effects(n: usize, k: usize, salt: f64) -> Vec<f64> {
    (0..n * k).map(|i| ((i as f64 * 0.618_033_988 + salt).sin() * 3.0).tan().clamp(-5.0, 5.0)).collect()
}

#[test]
fn each_summary_equals_its_own_bootstrap() {
    let seed = SeedSequence::from_u128(106_031);
    let one = effects(257, 1, 0.1);
    let tasks = effects(3 * 257 * 4, 1, 0.7);
    let other = effects(257, 1, 2.3);
    let (one_shape, task_shape) = ([257usize], [3usize, 257, 4]);
    let views =
        [ArrayView::new(&one, &one_shape), ArrayView::new(&tasks, &task_shape), ArrayView::new(&other, &one_shape)];
    let levels = [
        Levels::new((0.025, 0.975), 0.05, 5).unwrap(),
        Levels::new((0.025, 0.975), 0.05, 1).unwrap(),
        Levels::new((0.1, 0.9), 0.05, 2).unwrap(),
    ];
    let many = clustered_many(&views, 1_000, &seed, &levels).unwrap();
    for ((view, level), got) in views.iter().zip(levels).zip(&many) {
        let alone = clustered(*view, 1_000, &seed, level).unwrap();
        assert_eq!(got, &alone);
    }
}

#[test]
fn refuses_arrays_of_different_state_counts() {
    let seed = SeedSequence::from_u128(1);
    let (a, b) = (effects(10, 1, 0.0), effects(11, 1, 0.0));
    let views = [ArrayView::new(&a, &[10]), ArrayView::new(&b, &[11])];
    let levels = [Levels::default(); 2];
    let err = clustered_many(&views, 10, &seed, &levels).unwrap_err().to_string();
    assert!(err.contains("effects[1]") && err.contains("one state count"), "{err}");
    assert!(clustered_many(&[], 10, &seed, &[]).is_err());
    assert!(clustered_many(&views, 10, &seed, &levels[..1]).is_err());
}
