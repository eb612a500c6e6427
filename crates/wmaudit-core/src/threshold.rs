//! Float32 threshold replay: thresholds travel as strings of one small grammar, are parsed as
//! `np.float32(s)` parses them (to the nearest float64 first, then rounded to float32), and a
//! row escalates when `score > threshold` in float32, strictly.
//!
//! ```text
//! threshold = [sign] ( number | "inf" )
//! sign      = "+" | "-"
//! number    = ( digits [ "." [ digits ] ] | "." digits ) [ exponent ]
//! exponent  = ( "e" | "E" ) [ sign ] digits
//! digits    = 1*( "0" | "1" | ... | "9" )        ; ASCII only, no white space, no "_"
//! ```
//!
//! A `number` whose float32 value is infinite is refused: an infinite threshold is written
//! `inf`. `wmaudit.stats.reference.parse_threshold` is the same grammar in plain Python, with
//! the same messages.

use std::fmt::Write;

use crate::error::{reserve, Error, InvalidInput, Result};

/// One threshold for every row, or one per row.
#[derive(Debug, Clone, Copy)]
pub enum Thresholds<'a, S: AsRef<str>> {
    Shared(&'a S),
    PerRow(&'a [S]),
}

struct Exponent<'a> {
    negative: bool,
    /// Empty when the number has no exponent.
    digits: &'a str,
}

/// A string of the grammar, split into its parts.
enum Scanned<'a> {
    Infinite { negative: bool },
    Number { negative: bool, integer: &'a str, fraction: &'a str, exponent: Exponent<'a> },
}

fn split_sign(text: &str) -> (bool, &str) {
    match text.as_bytes().first() {
        Some(b'-') => (true, &text[1..]),
        Some(b'+') => (false, &text[1..]),
        _ => (false, text),
    }
}

fn split_digits(text: &str) -> (&str, &str) {
    text.split_at(text.bytes().position(|b| !b.is_ascii_digit()).unwrap_or(text.len()))
}

/// The parts of `text` if it is a string of the grammar.
fn scan(text: &str) -> Option<Scanned<'_>> {
    let (negative, rest) = split_sign(text);
    if rest == "inf" {
        return Some(Scanned::Infinite { negative });
    }
    let (integer, rest) = split_digits(rest);
    let (fraction, rest) = rest.strip_prefix('.').map_or(("", rest), split_digits);
    if integer.is_empty() && fraction.is_empty() {
        return None;
    }
    let exponent = match rest.strip_prefix(['e', 'E']) {
        None if rest.is_empty() => Exponent { negative: false, digits: "" },
        None => return None,
        Some(after) => {
            let (negative, after) = split_sign(after);
            let (digits, rest) = split_digits(after);
            if digits.is_empty() || !rest.is_empty() {
                return None;
            }
            Exponent { negative, digits }
        }
    };
    Some(Scanned::Number { negative, integer, fraction, exponent })
}

/// Significant digits kept before the rest is folded into one nonzero digit. Every float64 and
/// every midpoint between two has at most 767 significant digits, so a number and its folded
/// form lie strictly between the same two of them and round alike.
const KEPT_DIGITS: usize = 800;

/// The exponent's value, saturated at a magnitude no digit count can offset.
fn exponent_value(exponent: &Exponent) -> i128 {
    const SATURATED: i128 = 1 << 100;
    let magnitude = exponent.digits.bytes().fold(0i128, |acc, b| (acc * 10 + i128::from(b - b'0')).min(SATURATED));
    if exponent.negative {
        -magnitude
    } else {
        magnitude
    }
}

/// The nearest float64 to the unsigned number `integer.fraction × 10^exponent`.
///
/// Rust's parser is correctly rounded, but it saturates long exponents before adding the
/// offset of long digit strings (`"0.<10^6 zeros>1e1000005"` comes out 0), so it only sees a
/// canonical `0.<digits>e<point>` with at most 801 digits and a small exponent.
fn nearest_f64(integer: &str, fraction: &str, exponent: &Exponent) -> f64 {
    let digits = || integer.bytes().chain(fraction.bytes());
    let total = integer.len() + fraction.len();
    let leading = digits().take_while(|&b| b == b'0').count();
    if leading == total {
        return 0.0;
    }
    let trailing = digits().rev().take_while(|&b| b == b'0').count();
    let significant = total - leading - trailing;
    // The number is 0.d1 d2 d3 … × 10^point with d1 nonzero.
    let point = integer.len() as i128 - leading as i128 + exponent_value(exponent);
    if point > 310 {
        return f64::INFINITY; // at least 10^309, beyond f64::MAX
    }
    if point < -330 {
        return 0.0; // below 10^-330, under half the smallest subnormal
    }
    let mut canonical = String::with_capacity(KEPT_DIGITS + 16);
    canonical.push_str("0.");
    canonical.extend(digits().skip(leading).take(significant.min(KEPT_DIGITS)).map(char::from));
    if significant > KEPT_DIGITS {
        canonical.push('1');
    }
    write!(canonical, "e{point}").expect("writing to a String cannot fail");
    canonical.parse().expect("a canonical decimal is valid Rust float syntax")
}

/// `text` quoted as Python's `ascii()` quotes it, so that the core's messages are the
/// reference's byte for byte (and always one line).
fn python_ascii(text: &str) -> String {
    let quote = if text.contains('\'') && !text.contains('"') { '"' } else { '\'' };
    let mut out = String::with_capacity(text.len() + 2);
    out.push(quote);
    for c in text.chars() {
        match c {
            '\\' => out.push_str("\\\\"),
            '\t' => out.push_str("\\t"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            c if c == quote => {
                out.push('\\');
                out.push(c);
            }
            ' '..='~' => out.push(c),
            _ => {
                let code = u32::from(c);
                let (kind, width) = match code {
                    0..0x100 => ('x', 2),
                    0x100..0x1_0000 => ('u', 4),
                    _ => ('U', 8),
                };
                write!(out, "\\{kind}{code:0width$x}").expect("writing to a String cannot fail");
            }
        }
    }
    out.push(quote);
    out
}

/// `(np.float32(text), float(text))` for a string of the grammar; otherwise the problem, to
/// be prefixed with the argument's name.
fn parse(text: &str) -> std::result::Result<(f32, f64), String> {
    let refusal = |problem: &str| format!("{} {problem}", python_ascii(text));
    match scan(text) {
        None => Err(refusal("is not a threshold (a decimal number or inf, optionally signed)")),
        Some(Scanned::Infinite { negative }) => {
            let wide = if negative { f64::NEG_INFINITY } else { f64::INFINITY };
            Ok((wide as f32, wide))
        }
        Some(Scanned::Number { negative, integer, fraction, exponent }) => {
            let magnitude = nearest_f64(integer, fraction, &exponent);
            let wide = if negative { -magnitude } else { magnitude };
            let narrow = wide as f32;
            if narrow.is_infinite() {
                let sign = if negative { "-" } else { "" };
                return Err(refusal(&format!("overflows float32 (write {sign}inf for an infinite threshold)")));
            }
            Ok((narrow, wide))
        }
    }
}

/// `np.float32(text)` for a string of the threshold grammar; anything else is refused.
pub fn parse_threshold(text: &str) -> Result<f32> {
    parse(text).map(|(narrow, _)| narrow).map_err(|problem| InvalidInput::new("threshold", problem))
}

fn check_scores(scores: &[f32]) -> Result<()> {
    match scores.iter().position(|s| !s.is_finite()) {
        None => Ok(()),
        Some(i) => {
            Err(InvalidInput::new("scores", format!("contains a non-finite value ({}) at index {i}", scores[i])))
        }
    }
}

/// The thresholds of the rows, in both precisions: a shared one parsed once, per-row ones
/// parsed as they are reached.
enum RowThresholds<'a, S> {
    Shared((f32, f64)),
    PerRow(&'a [S]),
}

impl<'a, S: AsRef<str>> RowThresholds<'a, S> {
    fn new(rows: usize, thresholds: Thresholds<'a, S>) -> Result<Self> {
        match thresholds {
            Thresholds::Shared(text) => {
                parse(text.as_ref()).map(Self::Shared).map_err(|problem| InvalidInput::new("thresholds", problem))
            }
            Thresholds::PerRow(texts) if texts.len() != rows => Err(InvalidInput::new(
                "thresholds",
                format!("has {} entries but scores has {rows}; give one threshold or one per score", texts.len()),
            )),
            Thresholds::PerRow(texts) => Ok(Self::PerRow(texts)),
        }
    }

    fn row(&self, i: usize) -> Result<(f32, f64)> {
        match self {
            Self::Shared(value) => Ok(*value),
            Self::PerRow(texts) => {
                parse(texts[i].as_ref()).map_err(|problem| InvalidInput::new(format!("thresholds[{i}]"), problem))
            }
        }
    }
}

/// The escalation mask `score > np.float32(threshold)`.
pub fn replay<S: AsRef<str>>(scores: &[f32], thresholds: Thresholds<S>) -> Result<Vec<bool>, Error> {
    check_scores(scores)?;
    let rows = RowThresholds::new(scores.len(), thresholds)?;
    let mut mask = reserve("scores", scores.len(), "the escalation mask")?;
    for (i, &score) in scores.iter().enumerate() {
        mask.push(score > rows.row(i)?.0);
    }
    Ok(mask)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Divergence {
    pub rows: usize,
    /// Rows whose float32 score equals its float32 threshold exactly.
    pub equalities: usize,
    /// Rows whose decision differs under `float(score) > float(threshold)` in float64.
    pub flips: usize,
    pub escalations_float32: usize,
    pub escalations_float64: usize,
}

pub fn divergence<S: AsRef<str>>(scores: &[f32], thresholds: Thresholds<S>) -> Result<Divergence> {
    check_scores(scores)?;
    let rows = RowThresholds::new(scores.len(), thresholds)?;
    let mut out =
        Divergence { rows: scores.len(), equalities: 0, flips: 0, escalations_float32: 0, escalations_float64: 0 };
    for (i, &s) in scores.iter().enumerate() {
        let (t32, t64) = rows.row(i)?;
        let narrow = s > t32;
        let wide = f64::from(s) > t64;
        out.equalities += usize::from(s == t32);
        out.flips += usize::from(narrow != wide);
        out.escalations_float32 += usize::from(narrow);
        out.escalations_float64 += usize::from(wide);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(text: &str) -> u32 {
        parse_threshold(text).unwrap().to_bits()
    }

    fn refusal(text: &str) -> String {
        parse_threshold(text).unwrap_err().to_string()
    }

    #[test]
    fn double_rounding_matches_numpy() {
        // np.float32("1.0000000596046447753906250001") == 1.0 (float64 first, then float32).
        assert_eq!(parse_threshold("1.0000000596046447753906250001").unwrap(), 1.0);
        // Halfway between float32 1.0 and its successor, exactly: ties to even.
        assert_eq!(parse_threshold("1.000000059604644775390625").unwrap(), 1.0);
        assert_eq!(parse_threshold("0.1").unwrap(), 0.1f32);
    }

    #[test]
    fn the_grammar_accepts_every_form() {
        for (text, want) in [
            ("5", 5.0f32),
            ("+5", 5.0),
            ("-5", -5.0),
            ("5.", 5.0),
            (".5", 0.5),
            ("-.5", -0.5),
            ("5.25", 5.25),
            ("1e3", 1000.0),
            ("1E+3", 1000.0),
            ("1.e-3", 0.001),
            (".5e1", 5.0),
            ("007", 7.0),
            ("1e0000000000000000000000000003", 1000.0),
            ("inf", f32::INFINITY),
            ("+inf", f32::INFINITY),
            ("-inf", f32::NEG_INFINITY),
            ("3.4028234663852886e+38", f32::MAX),
            ("1e-50", 0.0),
        ] {
            assert_eq!(parse_threshold(text).unwrap(), want, "{text}");
        }
        assert_eq!(bits("-0"), (-0.0f32).to_bits());
        assert_eq!(bits("-0e-999999"), (-0.0f32).to_bits());
        assert_eq!(bits("1.401298464324817e-45"), 1);
        assert_eq!(bits("7e-46"), 0); // below half the smallest subnormal
        assert_eq!(bits("7.1e-46"), 1);
    }

    #[test]
    fn everything_else_is_refused() {
        for text in [
            "", " ", "+", "-", ".", "e5", ".e5", "5e", "5e+", "1_000", " 0.5", "0.5 ", "0.5\n", "1e5.5", "1.2.3",
            "--1", "+-1", "0x10", "nan", "NaN", "-nan", "Infinity", "infinity", "INF", "Inf", "+in", "inff", "١٢",
            "３", "1٣", "1,5", "1e٣",
        ] {
            let err = parse_threshold(text).unwrap_err();
            assert_eq!(err.argument, "threshold", "{text:?}");
            assert!(
                err.problem.ends_with("is not a threshold (a decimal number or inf, optionally signed)"),
                "{text:?}"
            );
        }
        assert_eq!(
            refusal("1_000"),
            "threshold: '1_000' is not a threshold (a decimal number or inf, optionally signed)"
        );
    }

    #[test]
    fn float32_overflow_is_refused_but_inf_is_not() {
        // float32's largest value rounds from up to half an ulp above it; from there on, infinity.
        assert_eq!(parse_threshold("3.4028235677973362e38").unwrap(), f32::MAX);
        assert_eq!(
            refusal("3.4028235677973366e38"),
            "threshold: '3.4028235677973366e38' overflows float32 (write inf for an infinite threshold)"
        );
        assert_eq!(refusal("-1e39"), "threshold: '-1e39' overflows float32 (write -inf for an infinite threshold)");
        assert!(parse_threshold("1e400").is_err());
        assert!(parse_threshold(&format!("1e{}", "9".repeat(40))).is_err());
        assert_eq!(parse_threshold(&format!("1e-{}", "9".repeat(40))).unwrap(), 0.0);
    }

    #[test]
    fn long_digit_strings_and_exponents_round_correctly() {
        let zeros = "0".repeat(1_000_000);
        // Python's float() gives 10000.0, 1.0 and 0.1 for these; Rust's own parser 0, inf, inf.
        assert_eq!(parse_threshold(&format!("0.{zeros}1e1000005")).unwrap(), 10000.0);
        assert_eq!(parse_threshold(&format!("1{zeros}e-1000000")).unwrap(), 1.0);
        assert_eq!(parse_threshold(&format!("{zeros}.1{zeros}")).unwrap(), 0.1);
        // Just above float32's midpoint 1 + 2^-24, but nearest to it in float64: double
        // rounding gives 1.0, as np.float32 does.
        let above_half = format!("1.000000059604644775390625{}1", "0".repeat(2000));
        assert_eq!(parse_threshold(&above_half).unwrap(), 1.0);
        // A float64 midpoint with a tail far beyond the kept digits: 1 + 2^-53 rounds to even
        // (1.0) in float64 unless anything follows it.
        let midpoint = "1.00000000000000011102230246251565404236316680908203125";
        assert_eq!(nearest_f64("1", &midpoint[2..], &Exponent { negative: false, digits: "" }), 1.0);
        let above = format!("{}{}1", &midpoint[2..], "0".repeat(5000));
        assert_eq!(nearest_f64("1", &above, &Exponent { negative: false, digits: "" }), 1.0f64.next_up());
    }

    #[test]
    fn messages_quote_as_python_ascii() {
        assert_eq!(python_ascii("1_000"), "'1_000'");
        assert_eq!(python_ascii("a'b"), "\"a'b\"");
        assert_eq!(python_ascii("a'b\""), "'a\\'b\"'");
        assert_eq!(python_ascii("\t\n\r\\\x07\x7f"), "'\\t\\n\\r\\\\\\x07\\x7f'");
        assert_eq!(python_ascii("é١３😀"), "'\\xe9\\u0661\\uff13\\U0001f600'");
    }

    #[test]
    fn per_row_refusals_name_the_row() {
        let texts = ["0.5".to_string(), "1_000".to_string()];
        let err = replay(&[0.1, 0.2], Thresholds::PerRow(&texts)).unwrap_err();
        assert_eq!(
            err.to_string(),
            "thresholds[1]: '1_000' is not a threshold (a decimal number or inf, optionally signed)"
        );
        let shared = " 0.5".to_string();
        assert!(divergence(&[0.1], Thresholds::Shared(&shared)).unwrap_err().to_string().starts_with("thresholds: "));
    }

    #[test]
    fn strict_comparison_and_flip_count() {
        let t = "0.1".to_string();
        let scores = [0.1f32, 0.2, 0.0];
        assert_eq!(replay(&scores, Thresholds::Shared(&t)).unwrap(), vec![false, true, false]);
        // float32(0.1) > 0.1 in float64, so the float64 path escalates the first row.
        let d = divergence(&scores, Thresholds::Shared(&t)).unwrap();
        assert_eq!((d.equalities, d.flips), (1, 1));
    }
}
