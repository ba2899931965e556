//! Where a value of a scenario file is: a lenient parse of RON and JSON text
//! into a tree of byte spans, so that an error found after deserialisation
//! (an unknown variable, a step out of range) can point at its text.
//!
//! serde gives line and column for syntax and type errors only; this tree is
//! read after a successful deserialisation, so it only needs to follow the
//! shapes both formats share: maps (`{"k": v}`), structs (`(k: v)`, named or
//! not), sequences (`[...]`, tuples), and scalars. Comments (`//`, `/* */`)
//! and strings with escapes are skipped correctly.

use crate::format::Span;

/// One step of a path into a scenario: a field or map key, or a sequence index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step<'a> {
    /// The value of a struct field or map entry.
    Field(&'a str),
    /// The key itself of a map entry (for an unknown name used as a key).
    Key(&'a str),
    /// The `n`-th element of a sequence.
    Index(usize),
}

#[derive(Debug)]
enum Kind {
    Map(Vec<(String, Span, Node)>),
    Seq(Vec<Node>),
    Scalar,
}

#[derive(Debug)]
struct Node {
    span: Span,
    kind: Kind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Tok {
    Open(u8),
    Close(u8),
    Colon,
    Comma,
    Str,
    Word,
}

fn lex(text: &str) -> Vec<(Tok, Span)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        match c {
            b' ' | b'\t' | b'\r' | b'\n' => i += 1,
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                i += 2;
                while i < b.len() && !(b[i] == b'*' && b.get(i + 1) == Some(&b'/')) {
                    i += 1;
                }
                i = (i + 2).min(b.len());
            }
            b'#' if b.get(i + 1) == Some(&b'!') => {
                // RON attributes `#![enable(...)]`: skip to the end of the line.
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'"' => {
                let start = i;
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                i = (i + 1).min(b.len());
                out.push((Tok::Str, Span::new(start, i)));
            }
            b'(' | b'[' | b'{' => {
                out.push((Tok::Open(c), Span::new(i, i + 1)));
                i += 1;
            }
            b')' | b']' | b'}' => {
                out.push((Tok::Close(c), Span::new(i, i + 1)));
                i += 1;
            }
            b':' => {
                out.push((Tok::Colon, Span::new(i, i + 1)));
                i += 1;
            }
            b',' => {
                out.push((Tok::Comma, Span::new(i, i + 1)));
                i += 1;
            }
            _ => {
                let start = i;
                while i < b.len()
                    && !b" \t\r\n\"()[]{}:,".contains(&b[i])
                    && !(b[i] == b'/' && matches!(b.get(i + 1), Some(b'/') | Some(b'*')))
                {
                    i += 1;
                }
                if i == start {
                    i += 1;
                }
                out.push((Tok::Word, Span::new(start, i)));
            }
        }
    }
    out
}

struct Parser<'t> {
    text: &'t str,
    toks: Vec<(Tok, Span)>,
    pos: usize,
}

impl Parser<'_> {
    fn peek(&self, k: usize) -> Option<Tok> {
        self.toks.get(self.pos + k).map(|t| t.0)
    }

    fn name(&self, s: Span) -> String {
        self.text[s.start..s.end].trim_matches('"').to_string()
    }

    fn value(&mut self, depth: usize) -> Option<Node> {
        if depth > 64 {
            return None;
        }
        let (tok, span) = *self.toks.get(self.pos)?;
        match tok {
            Tok::Str => {
                self.pos += 1;
                Some(Node {
                    span,
                    kind: Kind::Scalar,
                })
            }
            Tok::Word => {
                self.pos += 1;
                if self.peek(0) == Some(Tok::Open(b'(')) {
                    // A named struct, tuple or enum variant: `Name(...)`.
                    let mut n = self.group(depth)?;
                    n.span = span.to(n.span);
                    return Some(n);
                }
                Some(Node {
                    span,
                    kind: Kind::Scalar,
                })
            }
            Tok::Open(_) => self.group(depth),
            _ => None,
        }
    }

    /// `(...)`, `[...]` or `{...}` at the current token.
    fn group(&mut self, depth: usize) -> Option<Node> {
        let (Tok::Open(open), start) = *self.toks.get(self.pos)? else {
            return None;
        };
        let close = match open {
            b'(' => b')',
            b'[' => b']',
            _ => b'}',
        };
        self.pos += 1;
        let keyed = open != b'['
            && matches!(self.peek(0), Some(Tok::Str) | Some(Tok::Word))
            && self.peek(1) == Some(Tok::Colon);
        let mut entries = Vec::new();
        let mut items = Vec::new();
        loop {
            match self.peek(0)? {
                Tok::Close(c) if c == close => {
                    let end = self.toks[self.pos].1;
                    self.pos += 1;
                    let kind = if keyed {
                        Kind::Map(entries)
                    } else {
                        Kind::Seq(items)
                    };
                    return Some(Node {
                        span: start.to(end),
                        kind,
                    });
                }
                Tok::Comma => self.pos += 1,
                _ if keyed => {
                    let key_span = self.toks[self.pos].1;
                    self.pos += 1;
                    if self.peek(0) != Some(Tok::Colon) {
                        return None;
                    }
                    self.pos += 1;
                    let v = self.value(depth + 1)?;
                    entries.push((self.name(key_span), key_span, v));
                }
                _ => items.push(self.value(depth + 1)?),
            }
        }
    }
}

/// The span of the value (or key) at `path` in a RON or JSON text, or of the
/// deepest part of the path that was found; `None` when the text does not
/// parse this far.
pub fn locate(text: &str, path: &[Step<'_>]) -> Option<Span> {
    let mut p = Parser {
        text,
        toks: lex(text),
        pos: 0,
    };
    let root = p.value(0)?;
    let mut node = &root;
    let mut found = node.span;
    for step in path {
        match (step, &node.kind) {
            (Step::Field(f), Kind::Map(es)) => match es.iter().find(|e| e.0 == *f) {
                Some(e) => node = &e.2,
                None => return Some(found),
            },
            (Step::Key(f), Kind::Map(es)) => {
                return Some(es.iter().find(|e| e.0 == *f).map_or(found, |e| e.1));
            }
            (Step::Index(i), Kind::Seq(xs)) => match xs.get(*i) {
                Some(x) => node = x,
                None => return Some(found),
            },
            _ => return Some(found),
        }
        found = node.span;
    }
    Some(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at<'a>(text: &'a str, path: &[Step<'_>]) -> &'a str {
        let s = locate(text, path).unwrap();
        &text[s.start..s.end]
    }

    #[test]
    fn ron_and_json_paths() {
        let ron = r#"// a comment (with: brackets]
        Scenario(
            known: {"Pers": "Extroverted"},
            script: [
                (var: "Fat", hold: "Energized", until: 10), /* (var: "x") */
                (var: "Fat", hold: "Tired", from: 10),
            ],
        )"#;
        assert_eq!(at(ron, &[Step::Key("known"), Step::Key("Pers")]), "known");
        assert_eq!(
            at(ron, &[Step::Field("known"), Step::Key("Pers")]),
            "\"Pers\""
        );
        assert_eq!(
            at(ron, &[Step::Field("known"), Step::Field("Pers")]),
            "\"Extroverted\""
        );
        let p = [Step::Field("script"), Step::Index(1), Step::Field("from")];
        assert_eq!(at(ron, &p), "10");
        let p = [Step::Field("script"), Step::Index(1), Step::Field("hold")];
        assert_eq!(at(ron, &p), "\"Tired\"");
        let json = r#"{"script": [{"var": "Fat"}, {"var": "Exe\"r", "until": 3}]}"#;
        let p = [Step::Field("script"), Step::Index(1), Step::Field("until")];
        assert_eq!(at(json, &p), "3");
        let p = [Step::Field("script"), Step::Index(1), Step::Field("var")];
        assert_eq!(at(json, &p), "\"Exe\\\"r\"");
        // A path that leaves the text stops at the deepest part found.
        let p = [Step::Field("script"), Step::Index(7)];
        assert!(at(json, &p).starts_with('['));
        assert!(locate("", &p).is_none());
        assert!(locate("(((", &p).is_none());
    }
}
