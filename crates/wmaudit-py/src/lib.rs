//! `wmaudit._core`: converts Python/NumPy arguments, releases the GIL, calls wmaudit-core and
//! maps its errors to Python exceptions (bad input: ValueError; a buffer the allocator
//! refused: MemoryError; a panic: RuntimeError). No numerics live here.

use std::borrow::Cow;
use std::panic::{catch_unwind, AssertUnwindSafe};

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use wmaudit_core::bootstrap::{self, ArrayView, BootstrapSummary, Levels};
use wmaudit_core::error::reserve;
use wmaudit_core::threshold::{self, Thresholds};
use wmaudit_core::{digest, linalg, matched, quantile, rng, selection, stepdown, Error, InvalidInput, OutOfMemory};

fn value_error(err: InvalidInput) -> PyErr {
    PyValueError::new_err(err.to_string())
}

fn memory_error(err: OutOfMemory) -> PyErr {
    PyMemoryError::new_err(err.to_string())
}

fn core_error(err: Error) -> PyErr {
    match err {
        Error::InvalidInput(err) => value_error(err),
        Error::OutOfMemory(err) => memory_error(err),
    }
}

/// Run core work without the GIL; a panic becomes a RuntimeError instead of unwinding into Python.
fn detached<T: Send, E: Into<Error> + Send>(py: Python<'_>, work: impl FnOnce() -> Result<T, E> + Send) -> PyResult<T> {
    py.detach(|| catch_unwind(AssertUnwindSafe(work)))
        .map_err(|panic| {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            PyRuntimeError::new_err(format!("internal error in wmaudit core (please report): {what}"))
        })?
        .map_err(|err| core_error(err.into()))
}

fn contiguous<'a, T: numpy::Element>(argument: &str, array: &'a PyReadonlyArrayDyn<'_, T>) -> PyResult<&'a [T]> {
    // `as_slice` also accepts Fortran order (memory order); the core reads rows first.
    if !array.is_c_contiguous() {
        return Err(PyValueError::new_err(format!("{argument}: must be C-contiguous")));
    }
    array.as_slice().map_err(|_| PyValueError::new_err(format!("{argument}: must be C-contiguous")))
}

fn contiguous_1d<'a, T: numpy::Element>(argument: &str, array: &'a PyReadonlyArray1<'_, T>) -> PyResult<&'a [T]> {
    array.as_slice().map_err(|_| PyValueError::new_err(format!("{argument}: must be C-contiguous")))
}

/// The generator's start: `SeedSequence(seed)`, or the mixed pool of any other NumPy
/// `SeedSequence` (a spawn key, sequence entropy) when `pool` is given; `seed` is what the result
/// records either way.
fn seed_sequence(seed: u128, pool: Option<[u32; 4]>) -> rng::SeedSequence {
    pool.map_or_else(|| rng::SeedSequence::from_u128(seed), rng::SeedSequence::from_pool)
}

fn summary_dict<'py>(py: Python<'py>, s: BootstrapSummary, seed: u128, keep: bool) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("scheme", s.scheme.name())?;
    out.set_item("point", s.point)?;
    out.set_item("low", s.low)?;
    out.set_item("high", s.high)?;
    out.set_item("upper", s.upper)?;
    out.set_item("reps", s.reps)?;
    out.set_item("seed", seed)?;
    out.set_item("rng", s.rng)?;
    if keep {
        out.set_item("replicates", PyArray1::from_vec(py, s.replicates))?;
    } else {
        out.set_item("replicates", py.None())?;
    }
    Ok(out)
}

fn levels(interval: (f64, f64), alpha: f64, family_size: u64) -> PyResult<Levels> {
    Levels::new(interval, alpha, family_size).map_err(value_error)
}

#[pyfunction]
#[pyo3(signature = (effects, reps, seed, interval, alpha, family_size, keep_replicates, pool = None))]
#[allow(clippy::too_many_arguments)]
fn bootstrap_clustered<'py>(
    py: Python<'py>,
    effects: PyReadonlyArrayDyn<'py, f64>,
    reps: usize,
    seed: u128,
    interval: (f64, f64),
    alpha: f64,
    family_size: u64,
    keep_replicates: bool,
    pool: Option<[u32; 4]>,
) -> PyResult<Bound<'py, PyDict>> {
    let levels = levels(interval, alpha, family_size)?;
    let shape = effects.shape().to_vec();
    let data = contiguous("effects", &effects)?;
    let start = seed_sequence(seed, pool);
    let summary = detached(py, || bootstrap::clustered(ArrayView::new(data, &shape), reps, &start, levels))?;
    summary_dict(py, summary, seed, keep_replicates)
}

/// State-clustered bootstraps of several arrays over the same states on one draw of resamples;
/// each summary equals `bootstrap_clustered` of that array with the same seed.
#[pyfunction]
#[pyo3(signature = (effects, reps, seed, interval, alpha, family_sizes, keep_replicates, pool = None))]
#[allow(clippy::too_many_arguments)]
fn bootstrap_clustered_many<'py>(
    py: Python<'py>,
    effects: Vec<PyReadonlyArrayDyn<'py, f64>>,
    reps: usize,
    seed: u128,
    interval: (f64, f64),
    alpha: f64,
    family_sizes: Vec<u64>,
    keep_replicates: bool,
    pool: Option<[u32; 4]>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let levels: Vec<Levels> = family_sizes.iter().map(|&m| levels(interval, alpha, m)).collect::<PyResult<_>>()?;
    let shapes: Vec<Vec<usize>> = effects.iter().map(|e| e.shape().to_vec()).collect();
    let data: Vec<&[f64]> =
        effects.iter().enumerate().map(|(j, e)| contiguous(&format!("effects[{j}]"), e)).collect::<PyResult<_>>()?;
    let views: Vec<ArrayView> = data.iter().zip(&shapes).map(|(d, s)| ArrayView::new(d, s)).collect();
    let start = seed_sequence(seed, pool);
    let summaries = detached(py, || bootstrap::clustered_many(&views, reps, &start, &levels))?;
    summaries.into_iter().map(|s| summary_dict(py, s, seed, keep_replicates)).collect()
}

/// The bank schemes: `"stratified"` (states within banks) or `"crossed"` (seeds × states).
#[pyfunction]
#[pyo3(signature = (scheme, banks, reps, seed, interval, alpha, family_size, keep_replicates, pool = None))]
#[allow(clippy::too_many_arguments)]
fn bootstrap_banks<'py>(
    py: Python<'py>,
    scheme: &str,
    banks: Vec<PyReadonlyArrayDyn<'py, f64>>,
    reps: usize,
    seed: u128,
    interval: (f64, f64),
    alpha: f64,
    family_size: u64,
    keep_replicates: bool,
    pool: Option<[u32; 4]>,
) -> PyResult<Bound<'py, PyDict>> {
    let run = match scheme {
        "stratified" => bootstrap::stratified,
        "crossed" => bootstrap::crossed,
        other => return Err(PyValueError::new_err(format!("scheme: unknown bank scheme {other:?}"))),
    };
    let levels = levels(interval, alpha, family_size)?;
    let shapes: Vec<Vec<usize>> = banks.iter().map(|b| b.shape().to_vec()).collect();
    let data: Vec<&[f64]> =
        banks.iter().enumerate().map(|(i, b)| contiguous(&format!("banks[{i}]"), b)).collect::<PyResult<_>>()?;
    let views = bank_views(&data, &shapes);
    let start = seed_sequence(seed, pool);
    let summary = detached(py, || run(&views, reps, &start, levels))?;
    summary_dict(py, summary, seed, keep_replicates)
}

fn bank_views<'a>(data: &'a [&'a [f64]], shapes: &'a [Vec<usize>]) -> Vec<ArrayView<'a>> {
    data.iter().zip(shapes).map(|(d, s)| ArrayView::new(d, s)).collect()
}

fn scheme_named(scheme: &str) -> PyResult<bootstrap::Scheme> {
    match scheme {
        "state-clustered" => Ok(bootstrap::Scheme::Clustered),
        "bank-stratified" => Ok(bootstrap::Scheme::Stratified),
        "crossed-seed-state" => Ok(bootstrap::Scheme::Crossed),
        other => Err(PyValueError::new_err(format!("scheme: unknown scheme {other:?}"))),
    }
}

/// Break-even price of a frozen-threshold comparison: the regret and latency differences
/// bootstrapped with the same resampled states, and every replicate's root.
#[pyfunction]
#[pyo3(signature = (scheme, regret, latency, reps, seed, interval, pool = None))]
#[allow(clippy::too_many_arguments)]
fn break_even<'py>(
    py: Python<'py>,
    scheme: &str,
    regret: Vec<PyReadonlyArrayDyn<'py, f64>>,
    latency: Vec<PyReadonlyArrayDyn<'py, f64>>,
    reps: usize,
    seed: u128,
    interval: (f64, f64),
    pool: Option<[u32; 4]>,
) -> PyResult<Bound<'py, PyDict>> {
    let scheme = scheme_named(scheme)?;
    let regret_shapes: Vec<Vec<usize>> = regret.iter().map(|b| b.shape().to_vec()).collect();
    let latency_shapes: Vec<Vec<usize>> = latency.iter().map(|b| b.shape().to_vec()).collect();
    let regret_data: Vec<&[f64]> =
        regret.iter().enumerate().map(|(i, b)| contiguous(&format!("regret[{i}]"), b)).collect::<PyResult<_>>()?;
    let latency_data: Vec<&[f64]> =
        latency.iter().enumerate().map(|(i, b)| contiguous(&format!("latency[{i}]"), b)).collect::<PyResult<_>>()?;
    let start = seed_sequence(seed, pool);
    let regret_views = bank_views(&regret_data, &regret_shapes);
    let latency_views = bank_views(&latency_data, &latency_shapes);
    let out = detached(py, || {
        wmaudit_core::break_even::break_even(scheme, &regret_views, &latency_views, reps, &start, interval)
    })?;
    let dict = PyDict::new(py);
    dict.set_item("regret", summary_dict(py, out.regret, seed, true)?)?;
    dict.set_item("latency", summary_dict(py, out.latency, seed, true)?)?;
    dict.set_item("roots", PyArray1::from_vec(py, out.roots))?;
    dict.set_item("defined", out.defined)?;
    dict.set_item("crossing", out.crossing)?;
    dict.set_item("interval", out.interval)?;
    Ok(dict)
}

#[pyfunction]
#[pyo3(signature = (cost_medium, cost_full, counts, candidate_cost, draws, seed, pool = None))]
#[allow(clippy::too_many_arguments)]
fn matched_count_benchmark<'py>(
    py: Python<'py>,
    cost_medium: Vec<PyReadonlyArray1<'py, f64>>,
    cost_full: Vec<PyReadonlyArray1<'py, f64>>,
    counts: Vec<u64>,
    candidate_cost: f64,
    draws: usize,
    seed: u128,
    pool: Option<[u32; 4]>,
) -> PyResult<Bound<'py, PyDict>> {
    let medium: Vec<&[f64]> = cost_medium
        .iter()
        .enumerate()
        .map(|(i, a)| contiguous_1d(&format!("cost_medium[{i}]"), a))
        .collect::<PyResult<_>>()?;
    let full: Vec<&[f64]> = cost_full
        .iter()
        .enumerate()
        .map(|(i, a)| contiguous_1d(&format!("cost_full[{i}]"), a))
        .collect::<PyResult<_>>()?;
    let start = seed_sequence(seed, pool);
    let result = detached(py, || matched::matched_count(&medium, &full, &counts, candidate_cost, draws, &start))?;
    let out = PyDict::new(py);
    out.set_item("draw_costs", PyArray1::from_vec(py, result.draw_costs))?;
    out.set_item("expected_cost", result.expected_cost)?;
    out.set_item("tail_fraction", result.tail_fraction)?;
    out.set_item("candidate_cost", result.candidate_cost)?;
    out.set_item("draws", result.draws)?;
    out.set_item("seed", seed)?;
    out.set_item("rng", result.rng)?;
    Ok(out)
}

/// Thresholds arrive as one string or a list of strings (the Python layer normalizes them).
#[derive(FromPyObject)]
enum ThresholdArg {
    Shared(String),
    PerRow(Vec<String>),
}

impl ThresholdArg {
    fn view(&self) -> Thresholds<'_, String> {
        match self {
            ThresholdArg::Shared(s) => Thresholds::Shared(s),
            ThresholdArg::PerRow(v) => Thresholds::PerRow(v),
        }
    }
}

#[pyfunction]
fn replay_thresholds<'py>(
    py: Python<'py>,
    scores: PyReadonlyArray1<'py, f32>,
    thresholds: ThresholdArg,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let scores = contiguous_1d("scores", &scores)?;
    let mask = detached(py, || threshold::replay(scores, thresholds.view()))?;
    Ok(PyArray1::from_vec(py, mask))
}

#[pyfunction]
fn replay_divergence<'py>(
    py: Python<'py>,
    scores: PyReadonlyArray1<'py, f32>,
    thresholds: ThresholdArg,
) -> PyResult<Bound<'py, PyDict>> {
    let scores = contiguous_1d("scores", &scores)?;
    let d = detached(py, || threshold::divergence(scores, thresholds.view()))?;
    let out = PyDict::new(py);
    out.set_item("rows", d.rows)?;
    out.set_item("equalities", d.equalities)?;
    out.set_item("flips", d.flips)?;
    out.set_item("escalations_float32", d.escalations_float32)?;
    out.set_item("escalations_float64", d.escalations_float64)?;
    Ok(out)
}

#[pyfunction]
#[pyo3(signature = (scores, cost_escalated, cost_default, quantiles))]
fn select_threshold<'py>(
    py: Python<'py>,
    scores: PyReadonlyArray1<'py, f32>,
    cost_escalated: PyReadonlyArray1<'py, f64>,
    cost_default: PyReadonlyArray1<'py, f64>,
    quantiles: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let scores = contiguous_1d("scores", &scores)?;
    let escalated = contiguous_1d("cost_escalated", &cost_escalated)?;
    let default = contiguous_1d("cost_default", &cost_default)?;
    let s = detached(py, || selection::select_threshold(scores, escalated, default, quantiles))?;
    let out = PyDict::new(py);
    out.set_item("chosen", s.chosen)?;
    out.set_item("candidates", PyArray1::from_vec(py, s.candidates))?;
    out.set_item("costs", PyArray1::from_vec(py, s.costs))?;
    out.set_item("escalations", PyArray1::from_vec(py, s.escalations.into_iter().map(|e| e as i64).collect()))?;
    Ok(out)
}

/// `np.float32(text)` for a string of the threshold grammar (docs/release-format.md), as a
/// Python float; ValueError for anything else.
#[pyfunction]
fn parse_threshold(text: &str) -> PyResult<f32> {
    threshold::parse_threshold(text).map_err(value_error)
}

#[pyfunction]
fn mask_digest(py: Python<'_>, mask: PyReadonlyArrayDyn<'_, bool>) -> PyResult<String> {
    let mask = contiguous("mask", &mask)?;
    detached(py, || Ok::<_, Error>(digest::mask_digest(mask)))
}

#[pyfunction]
fn sha256_hex(py: Python<'_>, data: &[u8]) -> PyResult<String> {
    detached(py, || Ok::<_, Error>(digest::sha256_hex(data)))
}

#[pyfunction]
fn quantiles<'py>(py: Python<'py>, values: PyReadonlyArray1<'py, f64>, levels: Vec<f64>) -> PyResult<Vec<f64>> {
    let values = contiguous_1d("values", &values)?;
    detached(py, || quantile::quantiles(values, &levels))
}

/// The Romano–Wolf stepdown of a family whose joint replicates are the rows of `replicates`
/// `(members, reps)`: per member its upper bound's quantile level, the bound, the deciding step
/// and whether `bounds[j]` was rejected.
#[pyfunction]
fn romano_wolf_stepdown<'py>(
    py: Python<'py>,
    replicates: PyReadonlyArrayDyn<'py, f64>,
    bounds: Vec<f64>,
    alpha: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let shape = replicates.shape().to_vec();
    if shape.len() != 2 {
        return Err(PyValueError::new_err(format!("replicates: must be (members, reps), got shape {shape:?}")));
    }
    let values = row_major("replicates", &replicates, 2, "(members, reps)")?;
    let s = detached(py, || stepdown::stepdown(&values, shape[0], &bounds, alpha))?;
    let out = PyDict::new(py);
    out.set_item("level", s.level)?;
    out.set_item("upper", s.upper)?;
    out.set_item("step", s.step)?;
    out.set_item("rejected", s.rejected)?;
    Ok(out)
}

/// Outcomes `(states, candidates, 5)` of the rapier2d PushT replica for `actions` shaped
/// `(states, candidates, horizon, 2)`; parallel over states.
#[pyfunction]
fn pusht_rapier_rollouts<'py>(
    py: Python<'py>,
    states: PyReadonlyArrayDyn<'py, f64>,
    actions: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (s_shape, a_shape) = (states.shape().to_vec(), actions.shape().to_vec());
    if s_shape.len() != 2 || s_shape[1] != 5 {
        return Err(PyValueError::new_err(format!("states: must be (n_states, 5), got {s_shape:?}")));
    }
    if a_shape.len() != 4 || a_shape[0] != s_shape[0] || a_shape[3] != 2 {
        return Err(PyValueError::new_err(format!(
            "actions: must be (n_states, candidates, horizon, 2), got {a_shape:?}"
        )));
    }
    let flat = contiguous("states", &states)?;
    let acts = contiguous("actions", &actions)?;
    if flat.iter().chain(acts).any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err("states/actions: contain NaN or infinite values"));
    }
    let rows: Vec<[f64; 5]> = flat.chunks_exact(5).map(|c| [c[0], c[1], c[2], c[3], c[4]]).collect();
    let out = detached(py, || Ok::<_, Error>(wmaudit_pusht::rollouts(&rows, acts, a_shape[1], a_shape[2])))?;
    Ok(PyArray1::from_vec(py, out.into_iter().flatten().collect()))
}

/// A float64 array of exactly `ndim` dimensions as a row-major slice. Anything not C-contiguous
/// (strided, or Fortran-ordered: `as_slice` accepts those too, in memory order) is copied in
/// logical (row-major) order.
fn row_major<'a>(
    argument: &str,
    array: &'a PyReadonlyArrayDyn<'_, f64>,
    ndim: usize,
    what: &str,
) -> PyResult<Cow<'a, [f64]>> {
    if array.ndim() != ndim {
        return Err(PyValueError::new_err(format!("{argument}: must be {what}, got shape {:?}", array.shape())));
    }
    if array.is_c_contiguous() {
        if let Ok(slice) = array.as_slice() {
            return Ok(Cow::Borrowed(slice));
        }
    }
    Ok(Cow::Owned(array.as_array().iter().copied().collect()))
}

fn matrix_out<'py>(py: Python<'py>, rows: usize, cols: usize, values: Vec<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let array = Array2::from_shape_vec((rows, cols), values)
        .map_err(|e| PyRuntimeError::new_err(format!("internal error in wmaudit core (please report): {e}")))?;
    Ok(array.into_pyarray(py))
}

type RidgeParts<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

type PcaParts<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>);

/// PCA of `x` (n_samples, n_features): `(mean (d,), components (k, d), explained_variance (k,))`.
#[pyfunction]
fn pca_fit<'py>(py: Python<'py>, x: PyReadonlyArrayDyn<'py, f64>, k: usize) -> PyResult<PcaParts<'py>> {
    let shape = x.shape().to_vec();
    let data = row_major("x", &x, 2, "2-D (n_samples, n_features)")?;
    let pca = detached(py, || linalg::pca_fit(&data, shape[0], shape[1], k))?;
    Ok((
        PyArray1::from_vec(py, pca.mean),
        matrix_out(py, pca.n_components, pca.n_features, pca.components)?,
        PyArray1::from_vec(py, pca.explained_variance),
    ))
}

/// `(x - mean) @ components.T` as (n_samples, k).
#[pyfunction]
fn pca_transform<'py>(
    py: Python<'py>,
    x: PyReadonlyArrayDyn<'py, f64>,
    mean: PyReadonlyArrayDyn<'py, f64>,
    components: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (x_shape, c_shape) = (x.shape().to_vec(), components.shape().to_vec());
    let data = row_major("x", &x, 2, "2-D (n_samples, n_features)")?;
    let mean_values = row_major("mean", &mean, 1, "1-D (n_features,)")?;
    let comps = row_major("components", &components, 2, "2-D (k, n_features)")?;
    if c_shape[1] != mean_values.len() {
        return Err(PyValueError::new_err(format!(
            "components: has {} columns but mean has {} features",
            c_shape[1],
            mean_values.len()
        )));
    }
    if x_shape[1] != mean_values.len() {
        return Err(PyValueError::new_err(format!(
            "x: has {} features (columns) but the PCA was fitted on {}",
            x_shape[1],
            mean_values.len()
        )));
    }
    let out = detached(py, || linalg::project(&data, x_shape[0], &mean_values, &comps))?;
    matrix_out(py, x_shape[0], c_shape[0], out)
}

/// Ridge regression of `y` (n_samples,) or (n_samples, m) on `x` (n_samples, d):
/// `(coef (d, m), intercept (m,))`; a 1-D `y` is one target (m = 1).
#[pyfunction]
fn ridge_fit<'py>(
    py: Python<'py>,
    x: PyReadonlyArrayDyn<'py, f64>,
    y: PyReadonlyArrayDyn<'py, f64>,
    alpha: f64,
) -> PyResult<RidgeParts<'py>> {
    let (x_shape, y_shape) = (x.shape().to_vec(), y.shape().to_vec());
    let data = row_major("x", &x, 2, "2-D (n_samples, n_features)")?;
    let targets = match y_shape.len() {
        1 => row_major("y", &y, 1, "1-D or 2-D")?,
        _ => row_major("y", &y, 2, "1-D (n_samples,) or 2-D (n_samples, n_targets)")?,
    };
    if y_shape[0] != x_shape[0] {
        return Err(PyValueError::new_err(format!("y: has {} samples (rows) but x has {}", y_shape[0], x_shape[0])));
    }
    let m = if y_shape.len() == 1 { 1 } else { y_shape[1] };
    let ridge = detached(py, || linalg::ridge_fit(&data, x_shape[0], x_shape[1], &targets, m, alpha))?;
    Ok((matrix_out(py, ridge.n_features, ridge.n_targets, ridge.coef)?, PyArray1::from_vec(py, ridge.intercept)))
}

/// `x @ coef + intercept` as (n_samples, m).
#[pyfunction]
fn ridge_predict<'py>(
    py: Python<'py>,
    x: PyReadonlyArrayDyn<'py, f64>,
    coef: PyReadonlyArrayDyn<'py, f64>,
    intercept: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (x_shape, c_shape) = (x.shape().to_vec(), coef.shape().to_vec());
    let data = row_major("x", &x, 2, "2-D (n_samples, n_features)")?;
    let coef_values = row_major("coef", &coef, 2, "2-D (n_features, n_targets)")?;
    let intercept_values = row_major("intercept", &intercept, 1, "1-D (n_targets,)")?;
    if c_shape[1] != intercept_values.len() {
        return Err(PyValueError::new_err(format!(
            "intercept: has {} targets but coef has {} columns",
            intercept_values.len(),
            c_shape[1]
        )));
    }
    if x_shape[1] != c_shape[0] {
        return Err(PyValueError::new_err(format!(
            "x: has {} features (columns) but coef has {} rows",
            x_shape[1], c_shape[0]
        )));
    }
    let out = detached(py, || linalg::predict(&data, x_shape[0], &coef_values, &intercept_values))?;
    matrix_out(py, x_shape[0], c_shape[1], out)
}

/// NumPy's `default_rng(seed)` for the integer methods the core uses; exposed so the RNG
/// contract can be tested draw by draw against NumPy.
#[pyclass(name = "Generator", module = "wmaudit._core")]
struct PyGenerator(rng::Generator);

#[pymethods]
impl PyGenerator {
    #[new]
    fn new(seed: u128) -> Self {
        Self(rng::Generator::from_seed(seed))
    }

    /// `integers(0, high, size=size)` as int64.
    fn integers<'py>(&mut self, py: Python<'py>, high: u64, size: usize) -> PyResult<Bound<'py, PyArray1<i64>>> {
        if high == 0 || high > 1 << 63 {
            return Err(PyValueError::new_err(format!("high: must lie in [1, 2**63] for int64 output, got {high}")));
        }
        let mut out = reserve("size", size, "the draws").map_err(memory_error)?;
        out.resize(size, 0u64);
        self.0.integers_into(high, &mut out);
        Ok(PyArray1::from_vec(py, out.into_iter().map(|v| v as i64).collect()))
    }

    /// `choice(population, size=size, replace=False)`.
    fn choice<'py>(&mut self, py: Python<'py>, population: u64, size: u64) -> PyResult<Bound<'py, PyArray1<i64>>> {
        if size > population {
            return Err(PyValueError::new_err(format!("size: {size} exceeds population {population}")));
        }
        let sample = self.0.choice_without_replacement(population, size).map_err(memory_error)?;
        Ok(PyArray1::from_vec(py, sample))
    }

    fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("RNG_IDENTITY", rng::RNG_IDENTITY)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyGenerator>()?;
    m.add_function(wrap_pyfunction!(bootstrap_clustered, m)?)?;
    m.add_function(wrap_pyfunction!(bootstrap_clustered_many, m)?)?;
    m.add_function(wrap_pyfunction!(bootstrap_banks, m)?)?;
    m.add_function(wrap_pyfunction!(matched_count_benchmark, m)?)?;
    m.add_function(wrap_pyfunction!(replay_thresholds, m)?)?;
    m.add_function(wrap_pyfunction!(replay_divergence, m)?)?;
    m.add_function(wrap_pyfunction!(parse_threshold, m)?)?;
    m.add_function(wrap_pyfunction!(select_threshold, m)?)?;
    m.add_function(wrap_pyfunction!(mask_digest, m)?)?;
    m.add_function(wrap_pyfunction!(sha256_hex, m)?)?;
    m.add_function(wrap_pyfunction!(quantiles, m)?)?;
    m.add_function(wrap_pyfunction!(romano_wolf_stepdown, m)?)?;
    m.add_function(wrap_pyfunction!(break_even, m)?)?;
    m.add_function(wrap_pyfunction!(pusht_rapier_rollouts, m)?)?;
    m.add_function(wrap_pyfunction!(pca_fit, m)?)?;
    m.add_function(wrap_pyfunction!(pca_transform, m)?)?;
    m.add_function(wrap_pyfunction!(ridge_fit, m)?)?;
    m.add_function(wrap_pyfunction!(ridge_predict, m)?)?;
    Ok(())
}
