//! Where a field is written in a TOML text, and which field a byte offset belongs to.
//!
//! serde forgets where a value came from, and the semantic checks run after deserialisation on
//! plain numbers. To still point a user at the line to fix, the text is parsed a second time
//! with toml_edit's `ImDocument`, which keeps the byte span of every key, value and table
//! header. Only error paths do this, so the cost of the second parse is paid only on failure.

use std::fmt::Write as _;
use std::ops::Range;

use toml_edit::{ImDocument, Item, Table, Value};

/// One step of a path into a TOML document: a key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathSeg {
    Key(String),
    Index(usize),
}

impl From<&str> for PathSeg {
    fn from(k: &str) -> Self {
        PathSeg::Key(k.to_owned())
    }
}

impl From<usize> for PathSeg {
    fn from(i: usize) -> Self {
        PathSeg::Index(i)
    }
}

/// Builds a path from keys and indices: `keys!["cars", 1, "profile"]`.
macro_rules! keys {
    ($($seg:expr),* $(,)?) => { [$($crate::scenario::locate::PathSeg::from($seg)),*] };
}
pub(crate) use keys;

/// The path as a user would write it in a message: `cars[1].profile`.
pub fn field_name(path: &[PathSeg]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            PathSeg::Key(k) if out.is_empty() => out.push_str(k),
            PathSeg::Key(k) => {
                out.push('.');
                out.push_str(k);
            }
            PathSeg::Index(i) => {
                let _ = write!(out, "[{i}]");
            }
        }
    }
    out
}

/// 1-based line and column (in characters, as editors count) of a byte offset.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

/// Line and column of the value at `path` (for a table: its header), or `None` when the path
/// is not written in the text (a field left to its default, or a text that does not parse).
pub fn locate(text: &str, path: &[PathSeg]) -> Option<(usize, usize)> {
    let doc = ImDocument::parse(text).ok()?;
    let mut node = Node::Item(doc.as_item());
    let mut key_span = None;
    for seg in path {
        let (k, child) = node.child(seg)?;
        key_span = k;
        node = child;
    }
    let span = node.span().or(key_span)?;
    Some(line_col(text, span.start))
}

/// Like [`locate`], but when the field is absent (a required key left out, a default that
/// fails a check) points at the nearest enclosing table that is written, and at 1:1 when
/// nothing is: the user still gets a line to start from.
pub fn locate_or_enclosing(text: &str, path: &[PathSeg]) -> (usize, usize) {
    (0..=path.len())
        .rev()
        .find_map(|n| locate(text, &path[..n]).filter(|_| n > 0))
        .unwrap_or((1, 1))
}

/// The path of the narrowest key or value whose span contains `offset`: turns the byte span
/// of a toml/serde error back into the field name the user wrote. With `tables_only`, only
/// tables count: a "missing field" error spans the table the field is missing from, and the
/// keys inside it are not the culprit. Empty when nothing matches (the root table).
pub fn path_at(text: &str, offset: usize, tables_only: bool) -> Vec<PathSeg> {
    let Ok(doc) = ImDocument::parse(text) else {
        return Vec::new();
    };
    let mut best: Option<(usize, Vec<PathSeg>)> = None;
    let mut path = Vec::new();
    visit(Node::Item(doc.as_item()), &mut path, &mut |p, span, is_table| {
        let narrower = best.as_ref().is_none_or(|(len, _)| span.len() < *len);
        if span.contains(&offset) && narrower && (is_table || !tables_only) {
            best = Some((span.len(), p.to_vec()));
        }
    });
    best.map(|(_, p)| p).unwrap_or_default()
}

/// Receives a path, a span, and whether the span is a table's.
type Visitor<'a> = dyn FnMut(&[PathSeg], Range<usize>, bool) + 'a;

/// Calls `f` with the path and span of every key and every value below `node`, and whether
/// that span is a table's.
fn visit(node: Node<'_>, path: &mut Vec<PathSeg>, f: &mut Visitor<'_>) {
    for (seg, key_span, child) in node.children() {
        path.push(seg);
        if let Some(s) = key_span {
            f(path, s, false);
        }
        if let Some(s) = child.span() {
            f(path, s, child.is_table());
        }
        visit(child, path, f);
        path.pop();
    }
}

/// A position in the document. toml_edit hands out tables of an array of tables as `&Table`
/// and array elements as `&Value`, not as `&Item`, hence the three cases.
#[derive(Clone, Copy)]
enum Node<'a> {
    Item(&'a Item),
    Table(&'a Table),
    Value(&'a Value),
}

type Child<'a> = (Option<Range<usize>>, Node<'a>);

impl<'a> Node<'a> {
    fn normal(self) -> Self {
        match self {
            Node::Item(Item::Table(t)) => Node::Table(t),
            Node::Item(Item::Value(v)) => Node::Value(v),
            other => other,
        }
    }

    fn is_table(self) -> bool {
        matches!(self.normal(), Node::Table(_) | Node::Value(Value::InlineTable(_)))
    }

    fn span(self) -> Option<Range<usize>> {
        match self {
            Node::Item(i) => i.span(),
            Node::Table(t) => t.span(),
            Node::Value(v) => v.span(),
        }
    }

    fn child(self, seg: &PathSeg) -> Option<Child<'a>> {
        let entry = |(k, i): (&toml_edit::Key, &'a Item)| (k.span(), Node::Item(i).normal());
        match (self.normal(), seg) {
            (Node::Table(t), PathSeg::Key(k)) => t.get_key_value(k).map(entry),
            (Node::Value(Value::InlineTable(t)), PathSeg::Key(k)) => t.get_key_value(k).map(entry),
            (Node::Item(Item::ArrayOfTables(a)), PathSeg::Index(i)) => {
                a.get(*i).map(|t| (None, Node::Table(t)))
            }
            (Node::Value(Value::Array(a)), PathSeg::Index(i)) => {
                a.get(*i).map(|v| (None, Node::Value(v)))
            }
            _ => None,
        }
    }

    fn children(self) -> Vec<(PathSeg, Option<Range<usize>>, Node<'a>)> {
        let keys: Vec<&str> = match self.normal() {
            Node::Table(t) => t.iter().map(|(k, _)| k).collect(),
            Node::Value(Value::InlineTable(t)) => t.iter().map(|(k, _)| k).collect(),
            Node::Item(Item::ArrayOfTables(a)) => {
                return a
                    .iter()
                    .enumerate()
                    .map(|(i, t)| (i.into(), None, Node::Table(t)))
                    .collect()
            }
            Node::Value(Value::Array(a)) => {
                return a
                    .iter()
                    .enumerate()
                    .map(|(i, v)| (i.into(), None, Node::Value(v)))
                    .collect()
            }
            _ => return Vec::new(),
        };
        keys.into_iter()
            .filter_map(|k| {
                let seg = PathSeg::from(k);
                self.child(&seg).map(|(span, child)| (seg, span, child))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "\
name = \"x\"
laps = 2
[[cars]]
id = \"a\"
[[cars]]
id = \"b\"
profile = \"p.toml\"
[plant]
substep_s = 0.001
";

    #[test]
    fn locates_values_headers_and_array_entries() {
        assert_eq!(locate(DOC, &keys!["laps"]), Some((2, 8)));
        assert_eq!(locate(DOC, &keys!["cars", 1, "profile"]), Some((7, 11)));
        assert_eq!(locate(DOC, &keys!["cars", 1]), Some((5, 1)));
        assert_eq!(locate(DOC, &keys!["plant"]), Some((8, 1)));
        assert_eq!(locate(DOC, &keys!["cars", 0, "profile"]), None);
    }

    #[test]
    fn absent_fields_fall_back_to_their_table_then_line_one() {
        assert_eq!(locate_or_enclosing(DOC, &keys!["cars", 0, "profile"]), (3, 1));
        assert_eq!(locate_or_enclosing(DOC, &keys!["plant", "vehicle", "m"]), (8, 1));
        assert_eq!(locate_or_enclosing(DOC, &keys!["track"]), (1, 1));
    }

    #[test]
    fn offsets_map_back_to_field_names() {
        let at = DOC.find("p.toml").unwrap();
        assert_eq!(field_name(&path_at(DOC, at, false)), "cars[1].profile");
        assert_eq!(field_name(&path_at(DOC, at, true)), "cars[1]");
        let at = DOC.find("substep_s").unwrap();
        assert_eq!(field_name(&path_at(DOC, at, false)), "plant.substep_s");
        assert_eq!(field_name(&path_at(DOC, 0, true)), "");
    }

    #[test]
    fn columns_count_characters_not_bytes() {
        assert_eq!(line_col("a = \"é\"\nb", 9), (2, 1));
        assert_eq!(line_col("é = 1", 4), (1, 4));
    }
}
