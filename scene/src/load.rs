//! Loading a scene: read the TOML file, apply `--set key=value` overrides by
//! dotted path, and deserialize typed sections with errors that name the
//! file, the line and the key.

use serde::de::DeserializeOwned;
use std::fmt;
use std::path::{Path, PathBuf};
use toml_edit::{DocumentMut, Item, Table, TableLike, Value};

/// Everything that can be wrong with a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read scene {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A syntax or type error. `line` and `column` are 1-based; `key` is
    /// the dotted key at that place (`run.end_time`, `probe[1].position`,
    /// `fluid.water[0].max[2]`) when one can be told.
    #[error("{file}:{line}:{column}: {}{message}", key_prefix(key))]
    Parse {
        file: String,
        line: usize,
        column: usize,
        key: Option<String>,
        message: String,
    },
    #[error("--set {set}: {message}")]
    Override { set: String, message: String },
    #[error("{file}: key `{key}`: {reason}")]
    Invalid {
        file: String,
        key: String,
        reason: String,
    },
}

fn key_prefix(key: &Option<String>) -> String {
    match key {
        Some(k) => format!("key `{k}`: "),
        None => String::new(),
    }
}

/// A scene document: its source name and TOML text after overrides.
#[derive(Clone, Debug)]
pub struct SceneDoc {
    /// File name (or `<embedded:NAME>`) used in error messages.
    pub file: String,
    /// The TOML text with every `--set` applied.
    pub text: String,
}

impl SceneDoc {
    /// Read `path` and apply the overrides in order.
    pub fn load(path: &Path, sets: &[String]) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_text(&path.display().to_string(), &text, sets)
    }

    /// Build from text (an embedded scene, a scene sent over the bus).
    pub fn from_text(file: &str, text: &str, sets: &[String]) -> Result<Self, SceneError> {
        let mut doc: DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| {
            let key = e.span().and_then(|r| key_on_line(text, r.start));
            parse_error(file, text, e.span(), key, e.message())
        })?;
        for set in sets {
            apply_set(&mut doc, set)?;
        }
        // Re-render only when something changed, so that line numbers in
        // errors match the file the user wrote.
        let text = if sets.is_empty() {
            text.to_string()
        } else {
            doc.to_string()
        };
        Ok(Self {
            file: file.to_string(),
            text,
        })
    }

    /// The document with every relative `fluid.mesh[*].file` made absolute
    /// against the scene file's folder: a scene sent as text (`configure`)
    /// reaches a node without its folder. A document that was not read
    /// from a file, or has no relative mesh path, is returned unchanged.
    pub fn with_absolute_mesh_paths(&self) -> SceneDoc {
        let path = Path::new(&self.file);
        let Some(dir) = path.parent().filter(|_| path.is_file()) else {
            return self.clone();
        };
        let dir = std::path::absolute(dir).unwrap_or_else(|_| dir.to_path_buf());
        let Ok(mut doc) = self.text.parse::<DocumentMut>() else {
            return self.clone();
        };
        let mut changed = false;
        let mut fix = |t: &mut dyn TableLike| {
            let Some(f) = t.get("file").and_then(|v| v.as_str()) else {
                return;
            };
            if Path::new(f).is_relative() {
                let abs = dir.join(f).display().to_string();
                t.insert("file", toml_edit::value(abs));
                changed = true;
            }
        };
        match doc.get_mut("fluid").and_then(|f| f.get_mut("mesh")) {
            Some(Item::ArrayOfTables(a)) => a.iter_mut().for_each(|t| fix(t)),
            Some(Item::Value(Value::Array(a))) => a
                .iter_mut()
                .filter_map(|v| v.as_inline_table_mut())
                .for_each(|t| fix(t)),
            _ => {}
        }
        if !changed {
            return self.clone();
        }
        SceneDoc {
            file: self.file.clone(),
            text: doc.to_string(),
        }
    }

    /// Deserialize the whole document into `T`.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, SceneError> {
        toml::from_str::<T>(&self.text).map_err(|e| {
            let key = e.span().and_then(|r| {
                key_at(&self.text, r.start).or_else(|| key_on_line(&self.text, r.start))
            });
            parse_error(&self.file, &self.text, e.span(), key, e.message())
        })
    }

    /// Does the document have a top-level table `name`?
    pub fn has_section(&self, name: &str) -> bool {
        self.text
            .parse::<DocumentMut>()
            .map(|d| d.get(name).is_some())
            .unwrap_or(false)
    }

    /// An error for a semantically invalid key (found after parsing).
    pub fn invalid(&self, key: impl Into<String>, reason: impl fmt::Display) -> SceneError {
        SceneError::Invalid {
            file: self.file.clone(),
            key: key.into(),
            reason: reason.to_string(),
        }
    }
}

fn parse_error(
    file: &str,
    text: &str,
    span: Option<std::ops::Range<usize>>,
    key: Option<String>,
    message: &str,
) -> SceneError {
    let (line, column) = match span {
        Some(r) => line_col(text, r.start),
        None => (0, 0),
    };
    SceneError::Parse {
        file: file.to_string(),
        line,
        column,
        key,
        message: message.trim().replace('\n', " "),
    }
}

/// 1-based line and column (in characters) of a byte offset; an offset
/// past the end or inside a character counts as the character's start.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |p| p + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// The dotted key whose key or value contains byte `offset` of a document
/// that parses (the innermost one), or the table whose header does.
fn key_at(text: &str, offset: usize) -> Option<String> {
    let doc = toml_edit::Document::parse(text).ok()?;
    let mut best: Option<(String, usize)> = None;
    walk_table(doc.as_table(), "", offset, &mut best);
    best.map(|(k, _)| k)
}

fn consider(
    span: Option<std::ops::Range<usize>>,
    path: &str,
    offset: usize,
    best: &mut Option<(String, usize)>,
) {
    if let Some(r) = span {
        let hit = r.start <= offset && (offset < r.end || r.start == r.end);
        let len = r.end.saturating_sub(r.start);
        if hit && best.as_ref().is_none_or(|(_, l)| len <= *l) {
            *best = Some((path.to_string(), len));
        }
    }
}

fn join(prefix: &str, key: &str) -> String {
    let bare = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    let key = if bare {
        key.to_string()
    } else {
        format!("{key:?}")
    };
    if prefix.is_empty() {
        key
    } else {
        format!("{prefix}.{key}")
    }
}

fn walk_table(table: &Table, prefix: &str, offset: usize, best: &mut Option<(String, usize)>) {
    for (k, item) in table.iter() {
        let path = join(prefix, k);
        consider(table.key(k).and_then(|k| k.span()), &path, offset, best);
        walk_item(item, &path, offset, best);
    }
}

fn walk_item(item: &Item, path: &str, offset: usize, best: &mut Option<(String, usize)>) {
    match item {
        Item::None => {}
        Item::Value(v) => walk_value(v, path, offset, best),
        Item::Table(t) => {
            consider(t.span(), path, offset, best);
            walk_table(t, path, offset, best);
        }
        Item::ArrayOfTables(a) => {
            for (i, t) in a.iter().enumerate() {
                let p = format!("{path}[{i}]");
                consider(t.span(), &p, offset, best);
                walk_table(t, &p, offset, best);
            }
        }
    }
}

fn walk_value(v: &Value, path: &str, offset: usize, best: &mut Option<(String, usize)>) {
    consider(v.span(), path, offset, best);
    match v {
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_value(e, &format!("{path}[{i}]"), offset, best);
            }
        }
        Value::InlineTable(t) => {
            for (k, e) in t.iter() {
                let p = join(path, k);
                consider(t.key(k).and_then(|k| k.span()), &p, offset, best);
                walk_value(e, &p, offset, best);
            }
        }
        _ => {}
    }
}

/// For text that does not parse: the key written on the line of byte
/// `offset` (`key = ...`, or a `[table]` header), prefixed by the table
/// header above it. A best guess from the text alone.
fn key_on_line(text: &str, offset: usize) -> Option<String> {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let line_no = text[..offset].matches('\n').count();
    let mut table = String::new();
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        let header = if let Some(rest) = line.strip_prefix("[[") {
            rest.split("]]").next().map(|n| {
                let n = n.trim().to_string();
                let c = counts.entry(n.clone()).or_insert(0);
                *c += 1;
                format!("{n}[{}]", *c - 1)
            })
        } else if let Some(rest) = line.strip_prefix('[') {
            rest.split(']').next().map(|n| n.trim().to_string())
        } else {
            None
        };
        if let Some(h) = header {
            table = h;
            if i == line_no {
                return (!table.is_empty()).then_some(table);
            }
            continue;
        }
        if i == line_no {
            let (k, _) = line.split_once('=')?;
            let k = k.trim();
            let plausible = !k.is_empty()
                && k.chars().all(|c| {
                    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '"' | '\'' | ' ')
                });
            if !plausible {
                return None;
            }
            return Some(if table.is_empty() {
                k.to_string()
            } else {
                format!("{table}.{k}")
            });
        }
        if i > line_no {
            break;
        }
    }
    None
}

/// Apply one `dotted.path=value` override. Numeric path segments index
/// arrays of tables (`probe.0.position=[1,0,0]`). The value is parsed as a
/// TOML value; if that fails it is taken as a string.
pub fn apply_set(doc: &mut DocumentMut, set: &str) -> Result<(), SceneError> {
    let err = |message: String| SceneError::Override {
        set: set.to_string(),
        message,
    };
    let (path, raw) = set
        .split_once('=')
        .ok_or_else(|| err("expected key=value".into()))?;
    let path = path.trim();
    let raw = raw.trim();
    if path.is_empty() {
        return Err(err("empty key".into()));
    }
    let value: Value = raw
        .parse::<Value>()
        .unwrap_or_else(|_| Value::from(raw.to_string()));
    let segments: Vec<&str> = path.split('.').collect();
    if segments.iter().any(|s| s.is_empty()) {
        return Err(err(format!("malformed key path `{path}`")));
    }
    let (last, parents) = segments
        .split_last()
        .ok_or_else(|| err("empty key".into()))?;
    let mut table: &mut dyn TableLike = doc.as_table_mut();
    let mut i = 0;
    while i < parents.len() {
        let seg = parents[i];
        if !table.contains_key(seg) {
            table.insert(seg, Item::Table(Table::new()));
        }
        let item = table
            .get_mut(seg)
            .ok_or_else(|| err(format!("cannot create `{seg}`")))?;
        table = match item {
            Item::ArrayOfTables(arr) => {
                let idx_str = parents
                    .get(i + 1)
                    .ok_or_else(|| err(format!("`{seg}` is an array: give an index")))?;
                let idx: usize = idx_str.parse().map_err(|_| {
                    err(format!("`{seg}` is an array: `{idx_str}` is not an index"))
                })?;
                let len = arr.len();
                i += 1;
                arr.get_mut(idx).ok_or_else(|| {
                    err(format!(
                        "`{seg}` has {len} entries; index {idx} is out of range"
                    ))
                })?
            }
            // Tables and inline tables (`edges = { u_min = "clamped", ... }`).
            other => other
                .as_table_like_mut()
                .ok_or_else(|| err(format!("`{seg}` is not a table")))?,
        };
        i += 1;
    }
    table.insert(last, Item::Value(value));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct S {
        a: A,
        #[serde(default)]
        probe: Vec<P>,
    }
    #[derive(Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct A {
        x: f64,
        n: [usize; 2],
    }
    #[derive(Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    struct P {
        name: String,
    }

    const TEXT: &str = "[a]\nx = 1.0\nn = [2, 3]\n\n[[probe]]\nname = \"A\"\n";

    /// Relative mesh files become absolute against the scene's folder;
    /// absolute ones and scenes given as text stay as they are.
    #[test]
    fn mesh_paths_are_made_absolute_against_the_scene_folder() {
        let dir = std::env::temp_dir().join(format!("scene-mesh-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text =
            "[fluid]\n[[fluid.mesh]]\nfile = \"m/a.stl\"\n[[fluid.mesh]]\nfile = \"/abs/b.obj\"\n";
        let path = dir.join("s.toml");
        std::fs::write(&path, text).unwrap();
        let doc = SceneDoc::load(&path, &[])
            .unwrap()
            .with_absolute_mesh_paths();
        let abs = std::path::absolute(&dir).unwrap().join("m/a.stl");
        assert!(
            doc.text
                .contains(&format!("{:?}", abs.display().to_string())),
            "{}",
            doc.text
        );
        assert!(doc.text.contains("\"/abs/b.obj\""), "{}", doc.text);
        let inline = SceneDoc::from_text("<t>", text, &[]).unwrap();
        assert_eq!(inline.with_absolute_mesh_paths().text, text);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn overrides_by_dotted_path() {
        let doc = SceneDoc::from_text(
            "t.toml",
            TEXT,
            &[
                "a.n=[40,40]".into(),
                "a.x=2.5".into(),
                "probe.0.name=B".into(),
            ],
        )
        .unwrap();
        let s: S = doc.parse().unwrap();
        assert_eq!(s.a.n, [40, 40]);
        assert_eq!(s.a.x, 2.5);
        assert_eq!(s.probe[0].name, "B");
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let text = "[a]\nx = 1.0\nn = [2, 3]\ncolour = 3\n";
        let e = SceneDoc::from_text("t.toml", text, &[])
            .unwrap()
            .parse::<S>()
            .unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("t.toml:4"), "{msg}");
        assert!(msg.contains("colour"), "{msg}");
    }

    #[test]
    fn bad_override_is_an_error() {
        assert!(SceneDoc::from_text("t", TEXT, &["noequals".into()]).is_err());
        assert!(SceneDoc::from_text("t", TEXT, &["probe.5.name=x".into()]).is_err());
        assert!(SceneDoc::from_text("t", TEXT, &["a.x.y=1".into()]).is_err());
    }
}
