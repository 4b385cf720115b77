//! Bounded fuzzing of the input-file parsers with proptest: the case count, byte-level and
//! structured mutations of real files, temporary files and the error-names-the-file check.
//!
//! Each crate's `tests/fuzz.rs` writes a generated or mutated file with [`TempFile`], calls the
//! real `load(path)` and checks the result:
//!
//! ```ignore
//! use proptest::prelude::*;
//! use testkit::fuzz;
//!
//! proptest! {
//!     #![proptest_config(fuzz::config())]
//!     #[test]
//!     fn mutated_machine_files(case in fuzz::mutated(seeds.len())) {
//!         let file = fuzz::TempFile::new("machine.toml");
//!         let path = file.write(&case.apply(&seeds[case.seed]));
//!         if let Err(e) = MachineDescription::load(path) {
//!             fuzz::check_names_file(&e, path)?;
//!         }
//!     }
//! }
//! ```
//!
//! The number of cases per property is [`CASES_VAR`] (default [`DEFAULT_CASES`]), so CI stays
//! short and a long run is one environment variable away.

use std::error::Error;
use std::path::{Path, PathBuf};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError};

/// Environment variable with the number of cases per property.
pub const CASES_VAR: &str = "XCAV_FUZZ_CASES";
/// Cases per property when [`CASES_VAR`] is not set: the whole set stays well under a minute.
pub const DEFAULT_CASES: u32 = 256;

/// Cases per property: [`CASES_VAR`], or [`DEFAULT_CASES`]. A value that is not a positive
/// integer panics, so that a mistyped long run does not silently run the short one.
pub fn cases() -> u32 {
    let v = std::env::var(CASES_VAR).ok();
    parse_cases(v.as_deref()).unwrap_or_else(|e| panic!("{e}"))
}

fn parse_cases(v: Option<&str>) -> Result<u32, String> {
    match v {
        None => Ok(DEFAULT_CASES),
        Some(v) => match v.trim().parse::<u32>() {
            Ok(n) if n > 0 => Ok(n),
            _ => Err(format!(
                "{CASES_VAR}={v:?} is not a positive number of cases"
            )),
        },
    }
}

/// The proptest configuration of every fuzz property: [`cases`] cases, shrinking bounded so
/// that a failure on a large file is reported in seconds, not minutes.
pub fn config() -> Config {
    Config {
        cases: cases(),
        max_shrink_iters: 4096,
        ..Config::default()
    }
}

/// Values that parsers get wrong: non-finite and huge floats, integers at and past the limits
/// of i64 / u64, empty strings and containers, a huge array and a long string.
pub fn interesting_tokens() -> Vec<String> {
    let mut t: Vec<String> = [
        "nan",
        "+nan",
        "-nan",
        "NaN",
        "inf",
        "+inf",
        "-inf",
        "Infinity",
        "-1",
        "0",
        "-0.0",
        "0.0",
        "1",
        "2",
        "1e308",
        "-1e308",
        "1e400",
        "1e-320",
        "4294967296",
        "9223372036854775807",
        "9223372036854775808",
        "-9223372036854775809",
        "18446744073709551615",
        "18446744073709551616",
        "\"\"",
        "\"boom\"",
        "\"\\u0000\"",
        "[]",
        "{}",
        "[[]]",
        "null",
        "true",
        "false",
        "1.5",
        "0x10",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    t.push(format!("[{}1e308]", "1e308, ".repeat(10_000)));
    t.push(format!("[{}0]", "0, ".repeat(10_000)));
    t.push(format!("\"{}\"", "a".repeat(65_536)));
    t
}

/// One edit of a file. Positions are taken modulo the number of lines, spans or bytes of the
/// text being edited, so that every mutation applies to every file (and shrinks toward 0).
#[derive(Debug, Clone)]
pub enum Mutation {
    /// Remove a line.
    DeleteLine(usize),
    /// Repeat a line right after itself (duplicate keys, duplicate rows).
    DuplicateLine(usize),
    /// Exchange two lines.
    SwapLines(usize, usize),
    /// Replace a number (a run of digits with sign, point, exponent) by an interesting token.
    ReplaceNumber(usize, usize),
    /// Replace the value after a `=` or `:` (up to `,`, `}` or the end of the line; a whole
    /// `[...]` array) by an interesting token.
    ReplaceValue(usize, usize),
    /// Replace a word (key, keyword, quoted string) by an interesting token.
    ReplaceWord(usize, usize),
    /// Insert an interesting token at a byte.
    InsertToken(usize, usize),
    /// Cut the file at a byte.
    Truncate(usize),
    /// Flip one bit of one byte (invalid UTF-8 included).
    FlipBit(usize, u8),
}

/// Applies `m` to `text`.
pub fn apply(text: &[u8], m: &Mutation) -> Vec<u8> {
    let tokens = interesting_tokens();
    let token = |i: &usize| tokens[i % tokens.len()].as_bytes().to_vec();
    match m {
        Mutation::DeleteLine(i) => edit_lines(text, |lines| {
            let k = i % lines.len();
            lines.remove(k);
        }),
        Mutation::DuplicateLine(i) => edit_lines(text, |lines| {
            let k = i % lines.len();
            lines.insert(k, lines[k].clone());
        }),
        Mutation::SwapLines(i, j) => edit_lines(text, |lines| {
            let (a, b) = (i % lines.len(), j % lines.len());
            lines.swap(a, b);
        }),
        Mutation::ReplaceNumber(at, t) => replace_span(text, &numbers(text), at, &token(t)),
        Mutation::ReplaceValue(at, t) => replace_span(text, &values(text), at, &token(t)),
        Mutation::ReplaceWord(at, t) => replace_span(text, &words(text), at, &token(t)),
        Mutation::InsertToken(at, t) => {
            let k = at % (text.len() + 1);
            let mut out = text[..k].to_vec();
            out.extend_from_slice(&token(t));
            out.extend_from_slice(&text[k..]);
            out
        }
        Mutation::Truncate(at) => text[..at % (text.len() + 1)].to_vec(),
        Mutation::FlipBit(at, bit) => {
            let mut out = text.to_vec();
            if !out.is_empty() {
                let k = at % out.len();
                out[k] ^= 1 << (bit % 8);
            }
            out
        }
    }
}

/// Any one [`Mutation`].
pub fn mutation() -> impl Strategy<Value = Mutation> {
    let i = any::<usize>;
    prop_oneof![
        1 => i().prop_map(Mutation::DeleteLine),
        1 => i().prop_map(Mutation::DuplicateLine),
        1 => (i(), i()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        // Values are where the validation bugs are: weighted up.
        3 => (i(), i()).prop_map(|(a, b)| Mutation::ReplaceNumber(a, b)),
        3 => (i(), i()).prop_map(|(a, b)| Mutation::ReplaceValue(a, b)),
        1 => (i(), i()).prop_map(|(a, b)| Mutation::ReplaceWord(a, b)),
        1 => (i(), i()).prop_map(|(a, b)| Mutation::InsertToken(a, b)),
        1 => i().prop_map(Mutation::Truncate),
        1 => (i(), any::<u8>()).prop_map(|(a, b)| Mutation::FlipBit(a, b)),
    ]
}

/// A structured case: which seed file, and one to four mutations applied in order.
#[derive(Debug, Clone)]
pub struct Mutated {
    /// Index of the seed file in the caller's list.
    pub seed: usize,
    /// The edits, applied in order.
    pub mutations: Vec<Mutation>,
}

impl Mutated {
    /// The seed with every mutation applied.
    pub fn apply(&self, seed: &[u8]) -> Vec<u8> {
        self.mutations
            .iter()
            .fold(seed.to_vec(), |text, m| apply(&text, m))
    }

    /// What every mutation changed, for a failure message: the line and the bytes before and
    /// after (the raw positions of `Debug` do not say which field was hit).
    pub fn describe(&self, seed: &[u8]) -> String {
        let mut text = seed.to_vec();
        let mut out = Vec::new();
        for m in &self.mutations {
            let next = apply(&text, m);
            out.push(format!("{m:?}: {}", diff(&text, &next)));
            text = next;
        }
        out.join("; ")
    }
}

/// Where `after` differs from `before`: the line and the changed bytes of each (shortened).
pub fn diff(before: &[u8], after: &[u8]) -> String {
    if before == after {
        return "no change".into();
    }
    let mut p = before.iter().zip(after).take_while(|(a, b)| a == b).count();
    let max_s = before.len().min(after.len()) - p;
    let mut s = before
        .iter()
        .rev()
        .zip(after.iter().rev())
        .take(max_s)
        .take_while(|(a, b)| a == b)
        .count();
    // Widen to whole tokens: `0.2 -> 0x10`, not `.2 -> x10`.
    let token = |c: u8| c.is_ascii_alphanumeric() || matches!(c, b'.' | b'_' | b'+' | b'-');
    while p > 0 && token(before[p - 1]) {
        p -= 1;
    }
    while s > 0 && token(before[before.len() - s]) && token(after[after.len() - s]) {
        s -= 1;
    }
    let line = before[..p].iter().filter(|&&c| c == b'\n').count() + 1;
    let show = |t: &[u8]| {
        let t = String::from_utf8_lossy(t);
        let short: String = t.chars().take(80).collect();
        if short.len() < t.len() {
            format!("{short:?}… ({} bytes)", t.len())
        } else {
            format!("{short:?}")
        }
    };
    format!(
        "line {line}: {} -> {}",
        show(&before[p..before.len() - s]),
        show(&after[p..after.len() - s])
    )
}

/// Adds `context` (e.g. [`Mutated::describe`]) to the message of a failed case.
pub fn explained<T>(
    r: Result<T, TestCaseError>,
    context: impl FnOnce() -> String,
) -> Result<T, TestCaseError> {
    r.map_err(|e| match e {
        TestCaseError::Fail(m) => TestCaseError::fail(format!("{m}\n  case: {}", context())),
        other => other,
    })
}

/// Structured cases over `n_seeds` seed files.
pub fn mutated(n_seeds: usize) -> impl Strategy<Value = Mutated> {
    assert!(n_seeds > 0, "mutations need at least one seed file");
    (0..n_seeds, proptest::collection::vec(mutation(), 1..=4))
        .prop_map(|(seed, mutations)| Mutated { seed, mutations })
}

/// Arbitrary input: random bytes, random text, or text over the characters of TOML, JSON and
/// CSV (so that the parsers' deeper states are reached too).
pub fn arbitrary_bytes() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..2048),
        any::<String>().prop_map(String::into_bytes),
        "[ \\[\\]{}=:,\"\\n.0-9a-z_+#-]{0,512}".prop_map(String::into_bytes),
    ]
}

/// `(start, end)` byte spans of the numbers of `text`.
fn numbers(text: &[u8]) -> Vec<(usize, usize)> {
    let num = |c: u8| c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'E' | b'+' | b'-' | b'_');
    let mut out = Vec::new();
    let mut k = 0;
    while k < text.len() {
        let starts = text[k].is_ascii_digit()
            || (matches!(text[k], b'-' | b'+') && text.get(k + 1).is_some_and(u8::is_ascii_digit));
        // Digits inside a word (`xcav11`) are not a number.
        let in_word = k > 0 && (text[k - 1].is_ascii_alphanumeric() || text[k - 1] == b'_');
        if starts && !in_word {
            let end = (k + 1..text.len())
                .find(|&e| !num(text[e]))
                .unwrap_or(text.len());
            out.push((k, end));
            k = end;
        } else {
            k += 1;
        }
    }
    out
}

/// `(start, end)` byte spans of the values after `=` or `:`.
fn values(text: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (k, &c) in text.iter().enumerate() {
        if c != b'=' && c != b':' {
            continue;
        }
        let mut s = k + 1;
        while s < text.len() && text[s] == b' ' {
            s += 1;
        }
        if s >= text.len() || text[s] == b'\n' {
            continue;
        }
        let end = if text[s] == b'[' {
            // The whole array, nested ones included.
            let mut depth = 0usize;
            let mut e = s;
            while e < text.len() {
                match text[e] {
                    b'[' => depth += 1,
                    b']' => {
                        depth -= 1;
                        if depth == 0 {
                            e += 1;
                            break;
                        }
                    }
                    _ => {}
                }
                e += 1;
            }
            e
        } else {
            (s..text.len())
                .find(|&e| matches!(text[e], b',' | b'}' | b'\n' | b'#'))
                .unwrap_or(text.len())
        };
        out.push((s, end));
    }
    out
}

/// `(start, end)` byte spans of the words and quoted strings of `text`.
fn words(text: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < text.len() {
        if text[k] == b'"' {
            let end = (k + 1..text.len())
                .find(|&e| text[e] == b'"' && text[e - 1] != b'\\' || text[e] == b'\n')
                .map_or(text.len(), |e| e + 1);
            out.push((k, end));
            k = end;
        } else if text[k].is_ascii_alphabetic() || text[k] == b'_' {
            let end = (k..text.len())
                .find(|&e| !(text[e].is_ascii_alphanumeric() || text[e] == b'_'))
                .unwrap_or(text.len());
            out.push((k, end));
            k = end;
        } else {
            k += 1;
        }
    }
    out
}

fn replace_span(text: &[u8], spans: &[(usize, usize)], at: &usize, by: &[u8]) -> Vec<u8> {
    if spans.is_empty() {
        return text.to_vec();
    }
    let (s, e) = spans[at % spans.len()];
    let mut out = text[..s].to_vec();
    out.extend_from_slice(by);
    out.extend_from_slice(&text[e..]);
    out
}

fn edit_lines(text: &[u8], f: impl FnOnce(&mut Vec<Vec<u8>>)) -> Vec<u8> {
    let mut lines: Vec<Vec<u8>> = text.split(|&c| c == b'\n').map(<[u8]>::to_vec).collect();
    f(&mut lines);
    lines.join(&b'\n')
}

/// A file in a fresh temporary directory, rewritten for every case; removed on drop.
pub struct TempFile {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

impl TempFile {
    /// A file named `name` (e.g. `fuzz-stack.toml`) in a new temporary directory.
    pub fn new(name: &str) -> Self {
        let dir = tempfile::Builder::new()
            .prefix("xcav-fuzz-")
            .tempdir()
            .unwrap_or_else(|e| panic!("creating a temporary directory: {e}"));
        let path = dir.path().join(name);
        TempFile { _dir: dir, path }
    }

    /// Writes `bytes` to the file and returns its path.
    pub fn write(&self, bytes: &[u8]) -> &Path {
        std::fs::write(&self.path, bytes)
            .unwrap_or_else(|e| panic!("writing {}: {e}", self.path.display()));
        &self.path
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The error and every `source()` below it, joined with `: ` (what a user reads).
pub fn error_chain(e: &(dyn Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut next = e.source();
    while let Some(s) = next {
        out.push_str(": ");
        out.push_str(&s.to_string());
        next = s.source();
    }
    out
}

/// Fails the case unless the error's chain names `path` (as `Path::display` writes it).
pub fn check_names_file(e: &(dyn Error + 'static), path: &Path) -> Result<(), TestCaseError> {
    let chain = error_chain(e);
    let name = path.display().to_string();
    if chain.contains(&name) {
        Ok(())
    } else {
        Err(TestCaseError::fail(format!(
            "the error does not name the file {name}: {chain}"
        )))
    }
}

/// A failed case: `what` went wrong, and the error.
pub fn fail(what: &str, e: impl std::fmt::Display) -> TestCaseError {
    TestCaseError::fail(format!("{what}: {e}"))
}

/// Every float of a TOML value with its dotted path (`.plant.initial[1]`), appended to `out`:
/// what a loaded file's "every number finite" check walks.
pub fn toml_floats(v: &toml::Value, path: &str, out: &mut Vec<(String, f64)>) {
    match v {
        toml::Value::Float(f) => out.push((path.to_string(), *f)),
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                toml_floats(x, &format!("{path}[{i}]"), out);
            }
        }
        toml::Value::Table(t) => {
            for (k, x) in t {
                toml_floats(x, &format!("{path}.{k}"), out);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_floats_are_found_with_their_paths() {
        let v: toml::Value = toml::from_str(
            "a = 1.5
[t]
x = [2.0, 3]
",
        )
        .unwrap();
        let mut out = Vec::new();
        toml_floats(&v, "", &mut out);
        assert_eq!(out, [(".a".to_string(), 1.5), (".t.x[0]".to_string(), 2.0)]);
    }

    #[test]
    fn spans_find_numbers_values_and_words() {
        let t = b"a_1 = -1.5e3 # x\nb = [1, [2]]\n\"k\": \"v\",\n";
        let n: Vec<&[u8]> = numbers(t).iter().map(|&(s, e)| &t[s..e]).collect();
        assert_eq!(n, [&b"-1.5e3"[..], b"1", b"2"]);
        let v: Vec<&[u8]> = values(t).iter().map(|&(s, e)| &t[s..e]).collect();
        assert_eq!(v, [&b"-1.5e3 "[..], b"[1, [2]]", b"\"v\""]);
        let w: Vec<&[u8]> = words(t).iter().map(|&(s, e)| &t[s..e]).collect();
        assert_eq!(w, [&b"a_1"[..], b"e3", b"x", b"b", b"\"k\"", b"\"v\""]);
    }

    #[test]
    fn line_edits_and_truncation() {
        let t = b"one\ntwo\nthree";
        // Positions wrap around: 4 is line 1 of 3.
        assert_eq!(apply(t, &Mutation::DeleteLine(4)), b"one\nthree");
        assert_eq!(
            apply(t, &Mutation::DuplicateLine(1)),
            b"one\ntwo\ntwo\nthree"
        );
        assert_eq!(apply(t, &Mutation::SwapLines(0, 2)), b"three\ntwo\none");
        assert_eq!(apply(t, &Mutation::Truncate(3)), b"one");
        assert_eq!(apply(b"", &Mutation::Truncate(7)), b"");
        assert_eq!(apply(b"", &Mutation::FlipBit(7, 3)), b"");
        assert_eq!(apply(b"\0", &Mutation::FlipBit(0, 9)), b"\x02");
        let nan = interesting_tokens()
            .iter()
            .position(|t| t == "nan")
            .unwrap();
        assert_eq!(
            apply(b"a = 1, b = 2", &Mutation::ReplaceNumber(1, nan)),
            b"a = 1, b = nan"
        );
        assert_eq!(apply(b"ab", &Mutation::InsertToken(1, nan)), b"ananb");
    }

    #[test]
    fn the_error_chain_is_walked() {
        #[derive(Debug)]
        struct Outer(std::io::Error);
        impl std::fmt::Display for Outer {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("reading")
            }
        }
        impl Error for Outer {
            fn source(&self) -> Option<&(dyn Error + 'static)> {
                Some(&self.0)
            }
        }
        let e = Outer(std::io::Error::other("/tmp/x.toml: gone"));
        assert_eq!(error_chain(&e), "reading: /tmp/x.toml: gone");
        assert!(check_names_file(&e, Path::new("/tmp/x.toml")).is_ok());
        assert!(check_names_file(&e, Path::new("/tmp/y.toml")).is_err());
    }

    #[test]
    fn diff_names_the_changed_line() {
        assert_eq!(
            diff(b"a = 1\nb = 2\n", b"a = 1\nb = nan\n"),
            "line 2: \"2\" -> \"nan\""
        );
        assert_eq!(diff(b"ab", b"ab"), "no change");
        assert_eq!(
            diff(b"x = 0.2,", b"x = 0x10,"),
            "line 1: \"0.2\" -> \"0x10\""
        );
        assert_eq!(diff(b"[abc]", b"[a]"), "line 1: \"abc\" -> \"a\"");
    }

    #[test]
    fn the_case_count_parses() {
        assert_eq!(parse_cases(None), Ok(DEFAULT_CASES));
        assert_eq!(parse_cases(Some(" 20000 ")), Ok(20_000));
        assert!(parse_cases(Some("0")).is_err());
        assert!(parse_cases(Some("lots")).is_err());
    }
}
