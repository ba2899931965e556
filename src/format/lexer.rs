//! The lexer: bytes to tokens with spans.
//!
//! Lexical rules (see `format.md`): whitespace is any byte `0..=32`; `/` starts a comment to the end of the
//! line (so `//` does too); identifiers start with an ASCII letter or `_` and continue with letters, digits,
//! `_ - . '`; a trailing `'` primes the name, and a lone `'` token primes the name before it (the parser
//! joins them); numbers have an optional sign, digits, an optional fraction and an optional exponent
//! (`1e-5`, `.5`, `-3.`). A run that starts like a number but is not one (`2D`, `1.2.3`) becomes a
//! [`TokenKind::DigitWord`]: a legal value name, an error anywhere a number or a variable name is needed.
//! Punctuation: `( ) [ ] * + - $ # !`. Names are interned ([`Interner`]), so tokens allocate nothing.

use super::diagnostic::{Diagnostic, ErrorKind, Source, Span};
use hashbrown::HashMap;

/// An interned name: an index into [`Interner`].
pub type Sym = u32;

/// Maps names (slices of the source text) to dense [`Sym`] ids and back.
#[derive(Debug, Default)]
pub struct Interner<'a> {
    map: HashMap<&'a str, Sym>,
    names: Vec<&'a str>,
}

impl<'a> Interner<'a> {
    /// An empty interner.
    pub fn new() -> Self {
        Interner::default()
    }

    /// The id of `name`, adding it if new.
    pub fn intern(&mut self, name: &'a str) -> Sym {
        if let Some(&s) = self.map.get(name) {
            return s;
        }
        let s = self.names.len() as Sym;
        self.names.push(name);
        self.map.insert(name, s);
        s
    }

    /// The id of `name` if it was interned.
    pub fn get(&self, name: &str) -> Option<Sym> {
        self.map.get(name).copied()
    }

    /// The text of `sym`.
    pub fn name(&self, sym: Sym) -> &'a str {
        self.names[sym as usize]
    }

    /// Number of distinct names.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True when nothing was interned.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// What a token is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TokenKind {
    /// An identifier; `primed` when it ended with `'` (the `'` is not part of `sym`).
    Name {
        /// The interned name without the trailing prime.
        sym: Sym,
        /// Whether a trailing `'` was present.
        primed: bool,
    },
    /// A number; its text is the token's span (numbers can also be value names).
    Number(f64),
    /// A word starting like a number that is not a number (`2D`, `1.2.3`); its text is the span.
    DigitWord,
    /// A lone `'` (primes the preceding name).
    Prime,
    /// `(`
    LParen,
    /// `)`
    RParen,
    /// `[`
    LBracket,
    /// `]`
    RBracket,
    /// `*`
    Star,
    /// `+`
    Plus,
    /// `-`
    Minus,
    /// `$`
    Dollar,
    /// `#`
    Hash,
    /// `!`
    Bang,
    /// End of input (always the last token; its span is empty, just after the last real token).
    Eof,
}

/// A token and where it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Token {
    /// What it is.
    pub kind: TokenKind,
    /// Its bytes in the source.
    pub span: Span,
}

fn is_ident_start(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b'_'
}

fn is_ident_continue(b: u8) -> bool {
    b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b'\'')
}

/// Strict number grammar: sign? (digits (. digits?)? | . digits) ([eE] sign? digits)?
fn is_number(s: &[u8]) -> bool {
    let mut i = 0;
    if i < s.len() && (s[i] == b'+' || s[i] == b'-') {
        i += 1;
    }
    let int_start = i;
    while i < s.len() && s[i].is_ascii_digit() {
        i += 1;
    }
    let mut digits = i - int_start;
    if i < s.len() && s[i] == b'.' {
        i += 1;
        let f = i;
        while i < s.len() && s[i].is_ascii_digit() {
            i += 1;
        }
        digits += i - f;
    }
    if digits == 0 {
        return false;
    }
    if i < s.len() && (s[i] == b'e' || s[i] == b'E') {
        i += 1;
        if i < s.len() && (s[i] == b'+' || s[i] == b'-') {
            i += 1;
        }
        let e = i;
        while i < s.len() && s[i].is_ascii_digit() {
            i += 1;
        }
        if i == e {
            return false;
        }
    }
    i == s.len()
}

/// Splits `src` into tokens, interning names into `interner`. The last token is always [`TokenKind::Eof`].
///
/// Errors: a non-UTF-8 byte or a character that starts no token (outside comments).
pub fn lex<'a>(src: &Source<'a>, interner: &mut Interner<'a>) -> Result<Vec<Token>, Diagnostic> {
    let text = src.text;
    let n = text.len();
    let mut toks = Vec::with_capacity(n / 6 + 16);
    let mut i = 0;
    while i < n {
        let b = text[i];
        if b <= 32 {
            i += 1;
            continue;
        }
        let start = i;
        let kind = match b {
            b'/' => {
                while i < n && text[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'(' => TokenKind::LParen,
            b')' => TokenKind::RParen,
            b'[' => TokenKind::LBracket,
            b']' => TokenKind::RBracket,
            b'*' => TokenKind::Star,
            b'$' => TokenKind::Dollar,
            b'#' => TokenKind::Hash,
            b'!' => TokenKind::Bang,
            b'\'' => TokenKind::Prime,
            _ if is_ident_start(b) => {
                i += 1;
                while i < n && is_ident_continue(text[i]) {
                    i += 1;
                }
                let mut end = i;
                let primed = text[end - 1] == b'\'';
                if primed {
                    end -= 1;
                }
                // ASCII only, so this cannot fail; map the impossible case to an error anyway.
                let name =
                    std::str::from_utf8(&text[start..end]).map_err(|_| invalid(src, start))?;
                toks.push(Token {
                    kind: TokenKind::Name {
                        sym: interner.intern(name),
                        primed,
                    },
                    span: Span::new(start, i),
                });
                continue;
            }
            b'+' | b'-' | b'.' | b'0'..=b'9' => {
                let numeric_start = match b {
                    b'+' | b'-' => {
                        let c = text.get(i + 1).copied().unwrap_or(0);
                        c.is_ascii_digit()
                            || (c == b'.' && text.get(i + 2).is_some_and(|d| d.is_ascii_digit()))
                    }
                    b'.' => text.get(i + 1).is_some_and(|d| d.is_ascii_digit()),
                    _ => true,
                };
                if !numeric_start {
                    match b {
                        b'+' => TokenKind::Plus,
                        b'-' => TokenKind::Minus,
                        _ => return Err(invalid(src, start)),
                    }
                } else {
                    i += 1;
                    while i < n {
                        let c = text[i];
                        if is_ident_continue(c)
                            || ((c == b'+' || c == b'-') && matches!(text[i - 1], b'e' | b'E'))
                        {
                            i += 1;
                        } else {
                            break;
                        }
                    }
                    let word = &text[start..i];
                    let kind = if is_number(word) {
                        // The grammar checked above is a subset of what `f64::from_str` accepts.
                        match std::str::from_utf8(word)
                            .ok()
                            .and_then(|s| s.parse::<f64>().ok())
                        {
                            Some(v) if v.is_infinite() => {
                                return Err(src.error(
                                    ErrorKind::BadNumber,
                                    Span::new(start, i),
                                    format!(
                                        "number `{}` is out of range",
                                        String::from_utf8_lossy(word)
                                    ),
                                    "expected a number of magnitude below 1.8e308",
                                ))
                            }
                            Some(v) => TokenKind::Number(v),
                            None => TokenKind::DigitWord,
                        }
                    } else {
                        TokenKind::DigitWord
                    };
                    toks.push(Token {
                        kind,
                        span: Span::new(start, i),
                    });
                    continue;
                }
            }
            _ => return Err(invalid(src, start)),
        };
        i += 1;
        toks.push(Token {
            kind,
            span: Span::new(start, i),
        });
    }
    let end = toks.last().map_or(0, |t: &Token| t.span.end);
    toks.push(Token {
        kind: TokenKind::Eof,
        span: Span::new(end, end),
    });
    Ok(toks)
}

fn invalid(src: &Source<'_>, at: usize) -> Diagnostic {
    let text = src.text;
    let b = text[at];
    if b < 128 {
        return src.error(
            ErrorKind::InvalidCharacter,
            Span::new(at, at + 1),
            format!("unexpected character `{}`", b as char),
            "expected a name, a number, a bracket, `*`, `+`, `-`, `$`, `#`, `!`, `'` or a `//` comment",
        );
    }
    // Decode one UTF-8 character if possible.
    let rest = &text[at..text.len().min(at + 4)];
    let valid = match std::str::from_utf8(rest) {
        Ok(s) => s.chars().next(),
        Err(e) if e.valid_up_to() > 0 => std::str::from_utf8(&rest[..e.valid_up_to()])
            .ok()
            .and_then(|s| s.chars().next()),
        Err(_) => None,
    };
    match valid {
        Some(c) => src.error(
            ErrorKind::InvalidCharacter,
            Span::new(at, at + c.len_utf8()),
            format!("unexpected character `{c}`"),
            "names, numbers and keywords are ASCII; non-ASCII text may appear only in comments",
        ),
        None => src.error(
            ErrorKind::InvalidCharacter,
            Span::new(at, at + 1),
            format!("invalid UTF-8 byte 0x{b:02X}"),
            "expected ASCII text (non-ASCII is allowed only in comments)",
        ),
    }
}
