//! Loading a scene: read the TOML file, apply `--set key=value` overrides by
//! dotted path, and deserialize typed sections with errors that name the
//! file, the line and the key.

use serde::de::DeserializeOwned;
use std::fmt;
use std::path::{Path, PathBuf};
use toml_edit::{DocumentMut, Item, Table, Value};

/// Everything that can be wrong with a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read scene {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}:{column}: {message}")]
    Parse {
        file: String,
        line: usize,
        column: usize,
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
        let mut doc: DocumentMut = text
            .parse()
            .map_err(|e: toml_edit::TomlError| parse_error(file, text, e.span(), e.message()))?;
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

    /// Deserialize the whole document into `T`.
    pub fn parse<T: DeserializeOwned>(&self) -> Result<T, SceneError> {
        toml::from_str::<T>(&self.text)
            .map_err(|e| parse_error(&self.file, &self.text, e.span(), e.message()))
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
        message: message.trim().replace('\n', " "),
    }
}

/// 1-based line and column of a byte offset.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
    (line, column)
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
    let mut table: &mut Table = doc.as_table_mut();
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
            Item::Table(t) => t,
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
            _ => return Err(err(format!("`{seg}` is not a table"))),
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
