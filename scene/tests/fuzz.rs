//! Bad input for the scene parser (property tests): arbitrary TOML-ish
//! text, mutated real scenes (`deploy/scenes/*.toml`) and arbitrary `--set`
//! overrides never panic, and every error names the file and a line inside
//! the text; a wrongly typed or malformed value of a key gives an error on
//! that key's line naming that key.

use std::path::Path;
use std::sync::OnceLock;

use proptest::prelude::*;
use scene::{validate_probes, ProbeSpec, RunSection, SceneDoc, SceneError};
use serde::Deserialize;

/// The top level of a scene as the shared crate sees it: `[run]` and
/// `[[probe]]` typed, the solver sections accepted as any TOML.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct Top {
    run: RunSection,
    #[serde(default)]
    probe: Vec<ProbeSpec>,
    #[serde(default)]
    fluid: Option<toml::Value>,
    #[serde(default)]
    structure: Option<toml::Value>,
    #[serde(default)]
    coupling: Option<toml::Value>,
}

/// The real scenes: (file name, text).
fn scenes() -> &'static [(String, String)] {
    static SCENES: OnceLock<Vec<(String, String)>> = OnceLock::new();
    SCENES.get_or_init(|| {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/scenes");
        let mut v: Vec<(String, String)> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .map(|p| {
                let text = std::fs::read_to_string(&p)
                    .unwrap_or_else(|e| panic!("reading {}: {e}", p.display()));
                let name = p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                (name, text)
            })
            .collect();
        v.sort();
        assert!(
            v.len() >= 3,
            "expected the scenes of deploy/scenes, found {}",
            v.len()
        );
        v
    })
}

/// Load, parse and validate like a binary does; return the first error.
fn load(file: &str, text: &str, sets: &[String]) -> Result<(), SceneError> {
    let doc = SceneDoc::from_text(file, text, sets)?;
    let top: Top = doc.parse()?;
    top.run.validate(&doc)?;
    validate_probes(&doc, &top.probe)?;
    for (i, p) in top.probe.iter().enumerate() {
        if p.position.is_some() {
            p.point(&doc, i)?;
        }
    }
    let _ = doc.has_section("fluid");
    Ok(())
}

/// Every error names `file`; a parse error has a line and column inside
/// `text` (1-based; a line past the last only for an error at the end).
fn check_error(e: &SceneError, file: &str, text: &str) -> Result<(), TestCaseError> {
    let shown = e.to_string();
    prop_assert!(!shown.is_empty());
    match e {
        SceneError::Parse {
            file: f,
            line,
            column,
            key,
            message,
        } => {
            prop_assert_eq!(f, file);
            let lines = text.lines().count().max(1);
            prop_assert!(
                *line >= 1 && *line <= lines + 1,
                "line {} of a {}-line text: {}",
                line,
                lines,
                shown
            );
            prop_assert!(*column >= 1, "column {}: {}", column, shown);
            prop_assert!(!message.is_empty(), "{}", shown);
            prop_assert!(
                shown.starts_with(&format!("{file}:{line}:{column}: ")),
                "{}",
                shown
            );
            if let Some(k) = key {
                prop_assert!(!k.is_empty(), "{}", shown);
                prop_assert!(shown.contains(&format!("key `{k}`")), "{}", shown);
            }
        }
        SceneError::Invalid { file: f, key, .. } => {
            prop_assert_eq!(f, file);
            prop_assert!(!key.is_empty(), "{}", shown);
        }
        SceneError::Override { set, .. } => {
            prop_assert!(shown.contains(set.as_str()), "{}", shown);
        }
        SceneError::Io { .. } => prop_assert!(false, "no file is read here: {}", shown),
    }
    Ok(())
}

/// Fragments that TOML scenes are made of, to build TOML-ish text.
fn fragment() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("[run]".to_string()),
        Just("[[probe]]".to_string()),
        Just("[fluid]".to_string()),
        Just("[structure.plate]".to_string()),
        Just("[[fluid.water]]".to_string()),
        Just("name = \"x\"".to_string()),
        Just("end_time = 1.0".to_string()),
        Just("output_interval = 0.01".to_string()),
        Just("kind = \"pressure\"".to_string()),
        Just("position = [1.0, 0.5, 0.0]".to_string()),
        Just("vtk = false".to_string()),
        Just("filter_hz = -3".to_string()),
        Just("\n".to_string()),
        Just(" = ".to_string()),
        Just("[".to_string()),
        Just("]".to_string()),
        Just("{".to_string()),
        Just("}".to_string()),
        Just("\"".to_string()),
        Just("'''".to_string()),
        Just("\"\"\"".to_string()),
        Just(",".to_string()),
        Just(".".to_string()),
        Just("#".to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("1e400".to_string()),
        Just("0x7f".to_string()),
        Just("1979-05-27T07:32:00Z".to_string()),
        Just("\u{0}".to_string()),
        Just("é".to_string()),
        Just("😀".to_string()),
        "[a-z_]{1,8}",
        "-?[0-9]{1,20}(\\.[0-9]{0,5})?",
        any::<String>(),
    ]
}

fn toml_ish() -> impl Strategy<Value = String> {
    prop::collection::vec(fragment(), 0..40).prop_map(|v| v.concat())
}

/// One edit of a text.
#[derive(Clone, Debug)]
enum Mutation {
    /// Delete `len` bytes at a position (fraction of the length).
    Delete(f64, usize),
    /// Insert a fragment at a position.
    Insert(f64, String),
    /// Replace the value of the n-th `key = value` line.
    ReplaceValue(usize, String),
    /// Duplicate the n-th line.
    DuplicateLine(usize),
    /// Swap two lines.
    SwapLines(usize, usize),
    /// Cut the text at a position.
    Truncate(f64),
    /// Flip one byte.
    FlipByte(f64, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0.0..1.0f64, 1..12usize).prop_map(|(p, n)| Mutation::Delete(p, n)),
        (0.0..1.0f64, fragment()).prop_map(|(p, s)| Mutation::Insert(p, s)),
        (any::<usize>(), fragment()).prop_map(|(i, s)| Mutation::ReplaceValue(i, s)),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        (0.0..1.0f64).prop_map(Mutation::Truncate),
        (0.0..1.0f64, any::<u8>()).prop_map(|(p, b)| Mutation::FlipByte(p, b)),
    ]
}

/// The byte offset at fraction `p` of `text`, moved back to a character boundary.
fn at(text: &str, p: f64) -> usize {
    let mut i = ((text.len() as f64) * p) as usize;
    i = i.min(text.len());
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply(text: &str, m: &Mutation) -> String {
    let lines: Vec<&str> = text.lines().collect();
    match m {
        Mutation::Delete(p, n) => {
            let i = at(text, *p);
            let mut j = (i + n).min(text.len());
            while !text.is_char_boundary(j) {
                j += 1;
            }
            format!("{}{}", &text[..i], &text[j..])
        }
        Mutation::Insert(p, s) => {
            let i = at(text, *p);
            format!("{}{s}{}", &text[..i], &text[i..])
        }
        Mutation::ReplaceValue(n, s) => {
            let kv: Vec<usize> = (0..lines.len())
                .filter(|&i| key_value_line(lines[i]).is_some())
                .collect();
            if kv.is_empty() {
                return text.to_string();
            }
            let li = kv[n % kv.len()];
            let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            if let Some((k, _)) = key_value_line(lines[li]) {
                out[li] = format!("{k} = {s}");
            }
            out.join("\n")
        }
        Mutation::DuplicateLine(n) if !lines.is_empty() => {
            let i = n % lines.len();
            let mut out = lines.clone();
            out.insert(i, lines[i]);
            out.join("\n")
        }
        Mutation::SwapLines(a, b) if !lines.is_empty() => {
            let mut out = lines.clone();
            out.swap(a % lines.len(), b % lines.len());
            out.join("\n")
        }
        Mutation::Truncate(p) => text[..at(text, *p)].to_string(),
        Mutation::FlipByte(p, b) => {
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let i = ((bytes.len() as f64) * p) as usize % bytes.len();
                bytes[i] ^= b | 1;
            }
            String::from_utf8_lossy(&bytes).into_owned()
        }
        _ => text.to_string(),
    }
}

/// `key = value` on one line (value complete on the line, no comment):
/// the key and the value.
fn key_value_line(line: &str) -> Option<(&str, &str)> {
    let (k, v) = line.split_once('=')?;
    let (k, v) = (k.trim(), v.trim());
    let bare = !k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    let balanced = v.matches('[').count() == v.matches(']').count()
        && v.matches('{').count() == v.matches('}').count();
    (bare && !v.is_empty() && balanced && !v.contains('#')).then_some((k, v))
}

/// The typed keys of the real scenes: (scene index, line index, dotted key)
/// for every one-line `key = value` directly in `[run]` or a `[[probe]]`.
fn typed_keys() -> &'static [(usize, usize, String)] {
    static KEYS: OnceLock<Vec<(usize, usize, String)>> = OnceLock::new();
    KEYS.get_or_init(|| {
        let mut out = Vec::new();
        for (si, (_, text)) in scenes().iter().enumerate() {
            let mut table = String::new();
            let mut probes = 0usize;
            for (li, line) in text.lines().enumerate() {
                let t = line.trim();
                if t == "[[probe]]" {
                    table = format!("probe[{probes}]");
                    probes += 1;
                } else if t.starts_with('[') {
                    table = t.trim_matches(|c| c == '[' || c == ']').to_string();
                } else if let Some((k, _)) = key_value_line(line) {
                    if table == "run" || table.starts_with("probe[") {
                        out.push((si, li, format!("{table}.{k}")));
                    }
                }
            }
        }
        assert!(out.len() > 20, "too few typed keys found: {}", out.len());
        out
    })
}

/// The text of scene `si` with the value on line `li` replaced by `value`.
fn with_value(si: usize, li: usize, value: &str) -> String {
    let text = &scenes()[si].1;
    text.lines()
        .enumerate()
        .map(|(i, l)| match key_value_line(l) {
            Some((k, _)) if i == li => format!("{k} = {value}"),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn the_real_scenes_load() {
    for (name, text) in scenes() {
        if let Err(e) = load(name, text, &[]) {
            panic!("{name}: {e}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    /// Arbitrary TOML-ish text never panics; errors name the file and a line.
    #[test]
    fn arbitrary_text_never_panics(text in toml_ish()) {
        if let Err(e) = load("fuzz.toml", &text, &[]) {
            check_error(&e, "fuzz.toml", &text)?;
        }
    }

    /// Completely arbitrary strings too.
    #[test]
    fn arbitrary_strings_never_panic(text in any::<String>()) {
        if let Err(e) = load("any.toml", &text, &[]) {
            check_error(&e, "any.toml", &text)?;
        }
    }

    /// Real scenes with up to four random edits never panic.
    #[test]
    fn mutated_real_scenes_never_panic(
        si in 0..scenes().len(),
        edits in prop::collection::vec(mutation(), 1..5),
    ) {
        let (name, text) = &scenes()[si];
        let mut t = text.clone();
        for m in &edits {
            t = apply(&t, m);
        }
        if let Err(e) = load(name, &t, &[]) {
            check_error(&e, name, &t)?;
        }
    }

    /// Arbitrary `--set` overrides on real scenes never panic; an error
    /// names the override (or, after it, the file).
    #[test]
    fn arbitrary_overrides_never_panic(
        si in 0..scenes().len(),
        sets in prop::collection::vec(
            prop_oneof![
                "[a-z_.0-9]{0,24}=[a-z0-9\\[\\]{}\",.= -]{0,16}",
                "(run|probe|fluid|structure|coupling)(\\.[a-z_0-9]{1,10}){0,3}=.{0,12}",
                any::<String>(),
            ],
            1..4,
        ),
    ) {
        let (name, text) = &scenes()[si];
        if let Err(e) = load(name, text, &sets) {
            if let SceneError::Override { set, .. } = &e {
                prop_assert!(sets.contains(set), "{}", e);
            }
            let shown = e.to_string();
            prop_assert!(!shown.is_empty());
            if let SceneError::Parse { file, line, .. } = &e {
                prop_assert_eq!(file, name);
                prop_assert!(*line >= 1, "{}", shown);
            }
        }
    }

    /// A wrongly typed value of a `[run]` or `[[probe]]` key: the error
    /// is on that key's line and names that key.
    #[test]
    fn a_wrongly_typed_value_names_its_file_line_and_key(
        ki in 0..typed_keys().len(),
        bad in prop_oneof![
            Just("{ bad = 1 }"),
            Just("[{}]"),
            Just("{}"),
            Just("[[1.0], [2.0]]"),
        ],
    ) {
        let (si, li, key) = &typed_keys()[ki];
        let name = &scenes()[*si].0;
        let text = with_value(*si, *li, bad);
        let e = match load(name, &text, &[]) {
            Ok(()) => return Err(TestCaseError::fail(format!("{name}: {key} = {bad} was accepted"))),
            Err(e) => e,
        };
        check_error(&e, name, &text)?;
        match &e {
            SceneError::Parse { line, key: Some(k), .. } => {
                prop_assert_eq!(*line, li + 1, "{}", e);
                prop_assert!(k.starts_with(key.as_str()), "expected key {}: {}", key, e);
            }
            _ => prop_assert!(false, "expected a parse error naming {}: {}", key, e),
        }
    }

    /// A malformed value (a syntax error) of any one-line key of a real
    /// scene: the error is on that line and names the key. (Not covered:
    /// an unclosed multi-line string, which runs to the end of the file,
    /// where TOML reports it.)
    #[test]
    fn a_malformed_value_names_its_file_line_and_key(
        si in 0..scenes().len(),
        n in any::<usize>(),
        bad in prop_oneof![
            Just("\"unterminated"),
            Just("= 1"),
            Just("1.2.3"),
            Just("[1, 2,, 3]"),
            Just("{ a = 1 b = 2 }"),
            Just("tru"),
            Just("0x"),
            Just("\"a\" \"b\""),
        ],
    ) {
        let (name, text) = &scenes()[si];
        let kv: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .filter_map(|(i, l)| key_value_line(l).map(|(k, _)| (i, k)))
            .collect();
        prop_assume!(!kv.is_empty());
        let (li, k) = kv[n % kv.len()];
        let bad_text = with_value(si, li, bad);
        let e = match load(name, &bad_text, &[]) {
            Ok(()) => return Err(TestCaseError::fail(format!("{name}:{}: {k} = {bad} was accepted", li + 1))),
            Err(e) => e,
        };
        check_error(&e, name, &bad_text)?;
        match &e {
            SceneError::Parse { line, key: Some(found), .. } => {
                prop_assert_eq!(*line, li + 1, "{}", e);
                prop_assert!(
                    found == k || found.ends_with(&format!(".{k}")),
                    "expected key {}: {}", k, e
                );
            }
            _ => prop_assert!(false, "expected a parse error naming {}: {}", k, e),
        }
    }
}

/// The error examples of deploy/scenes/README.md, exactly.
#[test]
fn the_documented_error_examples() {
    let run = "[run]\nname = \"a\"\nend_time = 1\noutput_interval = 1\n";
    let cases = [
        (
            "[run]\nname = \"a\"\nend_time = \"x\"\noutput_interval = 1\n".to_string(),
            "s.toml:3:12: key `run.end_time`: invalid type: string \"x\", expected f64",
        ),
        (
            format!("{run}[[probe]]\nname=\"p\"\nkind=\"pressure\"\n[[probe]]\nname=\"q\"\nkind=\"nope\"\n"),
            "s.toml:10:6: key `probe[1].kind`: unknown variant `nope`, expected one of `displacement`, `von_mises`, `pressure`, `water_height`, `surge_front`, `sensor`, `force`",
        ),
        (
            format!("{run}[[probe]]\nname=\"p\"\nkind=\"pressure\"\nposition=[1,\n \"a\"]\n"),
            "s.toml:9:2: key `probe[0].position[1]`: invalid type: string \"a\", expected f64",
        ),
        (
            "# c\n# d\n[fluid]\nx=1\n[run]\nname = \"a\"\nend_time = 1\n".to_string(),
            "s.toml:5:1: key `run`: missing field `output_interval`",
        ),
        (
            "[run]\nname = \"a\"\nend_time = = 1\n".to_string(),
            "s.toml:3:12: key `run.end_time`: extra `=`, expected nothing",
        ),
    ];
    for (text, want) in cases {
        let e = load("s.toml", &text, &[]).expect_err("a broken scene loaded");
        assert_eq!(e.to_string(), want);
    }
}

/// The one-line keys of the `[fluid]` and `[structure]` sections (and their
/// sub-tables) of the real scenes: (scene index, line index, dotted key).
fn solver_keys() -> &'static [(usize, usize, String)] {
    static KEYS: OnceLock<Vec<(usize, usize, String)>> = OnceLock::new();
    KEYS.get_or_init(|| {
        let mut out = Vec::new();
        for (si, (_, text)) in scenes().iter().enumerate() {
            let mut table = String::new();
            for (li, line) in text.lines().enumerate() {
                let t = line.trim();
                if t.starts_with('[') {
                    table = t.trim_matches(|c| c == '[' || c == ']').to_string();
                } else if let Some((k, _)) = key_value_line(line) {
                    if table.starts_with("fluid") || table.starts_with("structure") {
                        out.push((si, li, format!("{table}.{k}")));
                    }
                }
            }
        }
        assert!(out.len() > 50, "too few solver keys found: {}", out.len());
        out
    })
}

/// Validate the solver sections as the nodes do at `configure` (the fluid
/// without generating its particles; the structure's model is built).
fn validate_solvers(doc: &SceneDoc) -> Result<(), SceneError> {
    if doc.has_section("fluid") {
        let sc: fluid_node::participant::FluidScene = doc.parse()?;
        sc.fluid.validate(doc)?;
    }
    if doc.has_section("structure") {
        // Structures: one `[structure]` table or several `[[structure]]`.
        structure_node::Structures::from_doc(doc).map_err(|e| match e {
            structure_node::StructureError::Scene(e) => e,
            other => doc.invalid("structure", other.to_string()),
        })?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    /// A wrongly typed value of any `[fluid]` or `[structure]` key: refused,
    /// on that key's line, naming that key (or the table it sits in, for an
    /// array of tables).
    #[test]
    fn a_wrongly_typed_solver_value_names_its_key(
        ki in 0..solver_keys().len(),
        bad in prop_oneof![Just("{ bad = 1 }"), Just("\"text\""), Just("[[1.0], [2.0]]"), Just("true")],
    ) {
        let (si, li, key) = &solver_keys()[ki];
        // A structure's `name` is any string, and a mesh's `file` any path
        // (one that is not a readable mesh is refused when the geometry is built).
        let free_text = key.ends_with(".name") || key.ends_with(".file");
        prop_assume!(!(free_text && bad.starts_with('"')));
        let name = &scenes()[*si].0;
        let text = with_value(*si, *li, bad);
        let doc = match SceneDoc::from_text(name, &text, &[]) {
            Ok(d) => d,
            Err(e) => return check_error(&e, name, &text),
        };
        let e = match validate_solvers(&doc) {
            Ok(()) => return Err(TestCaseError::fail(format!("{name}: {key} = {bad} was accepted"))),
            Err(e) => e,
        };
        check_error(&e, name, &text)?;
        let leaf = key.rsplit('.').next().unwrap_or(key);
        prop_assert!(e.to_string().contains(leaf), "expected key {}: {}", key, e);
    }

    /// A numerically bad value (negative, zero, not finite, huge) of any
    /// `[fluid]` or `[structure]` key never panics; a refusal names a key
    /// of the section.
    #[test]
    fn bad_numbers_in_solver_sections_never_panic(
        ki in 0..solver_keys().len(),
        bad in prop_oneof![Just("-1"), Just("0"), Just("nan"), Just("-inf"), Just("1e300"), Just("[]"), Just("[-1.0, 0.0, nan]")],
    ) {
        let (si, li, key) = &solver_keys()[ki];
        let name = &scenes()[*si].0;
        let text = with_value(*si, *li, bad);
        let section = if key.starts_with("fluid") { "fluid" } else { "structure" };
        let Ok(doc) = SceneDoc::from_text(name, &text, &[]) else { return Ok(()) };
        if let Err(e) = validate_solvers(&doc) {
            check_error(&e, name, &text)?;
            let shown = e.to_string();
            prop_assert!(shown.contains(&format!("`{section}")), "{} = {}: {}", key, bad, shown);
        }
    }
}
