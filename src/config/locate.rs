//! Maps between dotted keys (`control.posture.k_s1`, `world.doors[1].y_m`) and positions in TOML text,
//! and applies `--set` overrides, so that every config error can name the file, line and column.

use std::ops::Range;

use toml_edit::{Document, Item, Table, Value};

/// 1-based (line, column) of byte offset `pos` in `text`.
pub fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(text.len());
    let before = text.get(..pos).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.chars().count(), |i| before[i + 1..].chars().count())
        + 1;
    (line, col)
}

/// The byte span of the value (or, failing that, the key) at dotted `key` in `doc`.
pub fn span_of(doc: &Document<&str>, key: &str) -> Option<Range<usize>> {
    enum Cur<'a> {
        Item(&'a Item),
        Table(&'a Table),
    }
    let mut cur = Cur::Item(doc.as_item());
    let mut key_span = None;
    for (name, index) in split_key(key) {
        let table_like: &dyn toml_edit::TableLike = match &cur {
            Cur::Item(i) => i.as_table_like()?,
            Cur::Table(t) => *t,
        };
        let (k, v) = table_like.get_key_value(name)?;
        key_span = k.span();
        cur = Cur::Item(v);
        if let Some(i) = index {
            match v {
                Item::ArrayOfTables(a) => cur = Cur::Table(a.get(i)?),
                Item::Value(Value::Array(a)) => return a.get(i).and_then(|v| v.span()),
                _ => return None,
            }
        }
    }
    match cur {
        Cur::Item(i) => i.span().or(key_span),
        Cur::Table(t) => t.span().or(key_span),
    }
}

/// Splits `a.b[2].c` into `[("a", None), ("b", Some(2)), ("c", None)]`.
fn split_key(key: &str) -> impl Iterator<Item = (&str, Option<usize>)> {
    key.split('.').map(|p| match p.split_once('[') {
        Some((name, rest)) => (name, rest.trim_end_matches(']').parse().ok()),
        None => (p, None),
    })
}

/// The dotted key whose key or value span contains byte offset `pos`, the innermost one.
pub fn key_at(doc: &Document<&str>, pos: usize) -> Option<String> {
    fn walk(t: &dyn toml_edit::TableLike, prefix: &str, pos: usize) -> Option<String> {
        for (name, item) in t.iter() {
            let path = if prefix.is_empty() {
                name.to_string()
            } else {
                format!("{prefix}.{name}")
            };
            let key_hit = t
                .get_key_value(name)
                .and_then(|(k, _)| k.span())
                .is_some_and(|s| s.contains(&pos));
            match item {
                Item::Table(sub) => {
                    if let Some(found) = walk(sub, &path, pos) {
                        return Some(found);
                    }
                    if key_hit {
                        return Some(path);
                    }
                }
                Item::Value(Value::InlineTable(sub)) => {
                    if let Some(found) = walk(sub, &path, pos) {
                        return Some(found);
                    }
                    if key_hit || item.span().is_some_and(|s| s.contains(&pos)) {
                        return Some(path);
                    }
                }
                Item::ArrayOfTables(arr) => {
                    for (i, sub) in arr.iter().enumerate() {
                        if let Some(found) = walk(sub, &format!("{path}[{i}]"), pos) {
                            return Some(found);
                        }
                    }
                }
                _ => {
                    if key_hit || item.span().is_some_and(|s| s.contains(&pos)) {
                        return Some(path);
                    }
                }
            }
        }
        None
    }
    walk(doc.as_table(), "", pos)
}

/// Why `--set` overrides could not be applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OverrideError {
    /// An argument is not of the form `KEY=VALUE`.
    #[error("expected KEY=VALUE, e.g. control.mode=flow")]
    NotKeyValue,
    /// The config text itself is not TOML.
    #[error("{0}")]
    Toml(#[from] toml_edit::TomlError),
    /// The key is empty.
    #[error("empty key in `{0}`")]
    EmptyKey(String),
    /// The key is not a dotted path of plain tables (an empty part, an array index).
    #[error("`{0}` is not a dotted key of plain tables")]
    NotDotted(String),
    /// A part of the key names a value, not a table.
    #[error("`{part}` in `{key}` is not a table")]
    NotATable {
        /// The part that is not a table.
        part: String,
        /// The whole key.
        key: String,
    },
}

/// Applies `KEY=VALUE` overrides to TOML `text`, returning the new text. A VALUE that is not valid
/// TOML is taken as a string, so `--set control.mode=flow` needs no quotes.
pub fn apply_overrides(text: &str, sets: &[(String, String)]) -> Result<String, OverrideError> {
    if sets.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: toml_edit::DocumentMut = text.parse()?;
    for (key, raw) in sets {
        let value: Value = match raw.trim().parse::<Value>() {
            Ok(v) => v,
            Err(_) => Value::from(raw.as_str()),
        };
        let parts: Vec<&str> = key.split('.').collect();
        let Some((last, tables)) = parts.split_last() else {
            return Err(OverrideError::EmptyKey(key.clone()));
        };
        if last.is_empty() || tables.iter().any(|p| p.is_empty() || p.contains('[')) {
            return Err(OverrideError::NotDotted(key.clone()));
        }
        let mut table: &mut Table = doc.as_table_mut();
        for p in tables {
            let entry = table.entry(p).or_insert_with(|| {
                let mut t = Table::new();
                t.set_implicit(true);
                Item::Table(t)
            });
            table = entry
                .as_table_mut()
                .ok_or_else(|| OverrideError::NotATable {
                    part: p.to_string(),
                    key: key.clone(),
                })?;
        }
        table.insert(last, Item::Value(value));
    }
    Ok(doc.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "[run]\ntick_ms = 200\n\n[control.posture]\nk_s1 = -0.24\n\n[[world.doors]]\ny_m = 3.0\n\n[[world.doors]]\ny_m = 7.5\n";

    #[test]
    fn spans_and_keys_agree() {
        let doc = Document::parse(DOC).unwrap();
        let s = span_of(&doc, "control.posture.k_s1").unwrap();
        assert_eq!(&DOC[s.clone()], "-0.24");
        assert_eq!(line_col(DOC, s.start), (5, 8));
        assert_eq!(
            key_at(&doc, s.start).as_deref(),
            Some("control.posture.k_s1")
        );
        let d = span_of(&doc, "world.doors[1].y_m").unwrap();
        assert_eq!(&DOC[d.clone()], "7.5");
        assert_eq!(key_at(&doc, d.start).as_deref(), Some("world.doors[1].y_m"));
        assert_eq!(span_of(&doc, "run.nope"), None);
    }

    #[test]
    fn overrides_replace_and_create() {
        let out = apply_overrides(
            DOC,
            &[
                ("control.mode".into(), "flow".into()),
                ("run.tick_ms".into(), "100".into()),
            ],
        )
        .unwrap();
        let v: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(v["run"]["tick_ms"].as_integer(), Some(100));
        assert_eq!(v["control"]["mode"].as_str(), Some("flow"));
        assert_eq!(v["control"]["posture"]["k_s1"].as_float(), Some(-0.24));
        assert!(apply_overrides(DOC, &[("run.tick_ms.x".into(), "1".into())]).is_err());
    }
}
