//! Diagnostics: byte spans, severities, error kinds and the rustc-like rendering of errors and warnings.

use serde::Serialize;
use std::fmt;

/// A half-open byte range `start..end` into the source text of a model file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub struct Span {
    /// Byte offset of the first byte.
    pub start: usize,
    /// Byte offset one past the last byte.
    pub end: usize,
}

impl Span {
    /// Creates the span `start..end`.
    pub fn new(start: usize, end: usize) -> Span {
        Span { start, end }
    }

    /// The smallest span covering both `self` and `other`.
    pub fn to(self, other: Span) -> Span {
        Span {
            start: self.start.min(other.start),
            end: self.end.max(other.end),
        }
    }
}

/// Whether a diagnostic stops loading (error) or is only advice (warning).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Severity {
    /// Fatal: no model is produced.
    Error,
    /// Not fatal: the model is produced and the warning is kept in [`crate::format::ModelAst::warnings`].
    Warning,
}

/// The kind of a diagnostic, one variant per distinct problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum ErrorKind {
    /// The file could not be read.
    Io,
    /// A byte that is not valid UTF-8 or a character that belongs to no token.
    InvalidCharacter,
    /// A word at top level that is not a declaration keyword.
    UnknownKeyword,
    /// A variable name that was not declared (or of the wrong kind for its place).
    UnknownVariable,
    /// A value name that belongs to no variable.
    UnknownValue,
    /// A value name that belongs to another variable than the one it is used under.
    WrongVariableValue,
    /// A `(NAME)` reference to a diagram that was not defined (before its use).
    UnknownDd,
    /// Two variables with the same name.
    DuplicateVariable,
    /// Two values with the same name within one variable.
    DuplicateValue,
    /// Two actions (or IR actions) with the same name.
    DuplicateAction,
    /// Two `dd` (or `adjunct`) definitions with the same name.
    DuplicateDd,
    /// Two children of one decision node for the same value.
    DuplicateChild,
    /// A declaration that may occur once occurs twice (`reward`, `discount`, a CPT in one action, ...).
    DuplicateDefinition,
    /// A name starting with a digit where a variable (or action, dd) name is required.
    NameStartsWithDigit,
    /// A variable declared with fewer than two values.
    TooFewValues,
    /// An action without a CPT for some state variable.
    MissingCpt,
    /// An action of a POMDP without an `observe` block or without an observation function for some variable.
    MissingObservation,
    /// An IR action without a cost for one of its values.
    MissingIrCost,
    /// No `(variables ...)` declaration.
    MissingVariables,
    /// No `action` at all.
    NoActions,
    /// No `discount`.
    MissingDiscount,
    /// `discount 1.0` without a `horizon`.
    DiscountOneWithoutHorizon,
    /// A discount outside `(0, 1]`.
    DiscountOutOfRange,
    /// A diagram given as discount that is not a constant.
    NonConstantDiscount,
    /// A reward or cost that mentions an observation variable.
    RewardOnObservation,
    /// A negative constant where a probability is expected (CPT, observation function, belief).
    NegativeProbability,
    /// The file ends where more input is required.
    Truncated,
    /// A closing bracket that does not match the open one, or one with nothing open.
    UnbalancedBracket,
    /// A token that does not fit the grammar at this place.
    UnexpectedToken,
    /// A token that looks like a number but is not one, or a number that is not allowed here.
    BadNumber,
    /// A SPUDD vector leaf whose length differs from its variable's number of values.
    VectorLength,
    /// A SPUDD vector leaf outside a CPT, observation function or belief factor.
    VectorOutsideCpt,
    /// Diagram nesting deeper than [`crate::format::parser::MAX_DEPTH`].
    TooDeep,
    /// A CPT or observation function that does not sum to 1 (reported by later stages).
    NotNormalized,
    /// Any other semantic problem found after parsing (reported by later stages).
    Semantic,
    /// XML that is not well formed, or an element or attribute where the POMDPX schema has none (POMDPX).
    MalformedXml,
    /// An action name that was not declared (`.pomdp`, POMDPX).
    UnknownAction,
    /// A table or matrix with more or fewer numbers than its shape needs (`.pomdp`, POMDPX).
    EntryCount,
    /// An action constraint that allows no action: an empty `allow ()` list, or
    /// rules whose allowed sets leave no action after some action and observation.
    EmptyConstraint,
    /// A construct the format allows but sperseus does not read (POMDPX `CONT` parameters, several
    /// action variables).
    Unsupported,
    /// Warning: distributions of a `.pomdp` or POMDPX file that sum to 1 only within the flat formats'
    /// tolerance (1e-5) were rescaled to sum to 1.
    Rescaled,
    /// Warning: a spelling the format does not define was read in its evident meaning (`values:
    /// rewards`), or a default was supplied (no `values:` line).
    Lenient,
    /// Warning: a `.pomdp` file with discount 1, which has no way to give a horizon: solving needs
    /// `--horizon H` (or `--discount G < 1`).
    UndiscountedWithoutHorizon,
    /// Warning: every state variable of a POMDPX file is declared fully observable
    /// (`fullyObs="true"`): the model is an MDP and its observations are ignored; or fully
    /// observed variables start uncertain with too many joint values to be known at step 0
    /// ([`crate::model::MAX_KNOWN_STARTS`]).
    FullyObservedStart,
    /// Warning: a decision node leaves some values out (they mean 0).
    OmittedValues,
    /// Warning: two predefined names `<var><val>` spell the same string.
    PredefinedCollision,
    /// Warning: a user `dd` has the name of a predefined diagram and hides it.
    PredefinedShadowed,
}

/// An error or warning about a model file, with its position and the source line, rendered like rustc.
///
/// Kept at most 128 bytes (boxed strings, `u32` line and column) so `Result<_, Diagnostic>` stays cheap.
///
/// `Display` gives [`Diagnostic::render`].
#[derive(Debug, Clone, PartialEq, thiserror::Error, Serialize)]
#[error("{}", self.render())]
pub struct Diagnostic {
    /// Error or warning.
    pub severity: Severity,
    /// What went wrong.
    pub kind: ErrorKind,
    /// The file name as given to the parser.
    pub file: Box<str>,
    /// 1-based line of `span.start`.
    pub line: u32,
    /// 1-based column of `span.start`, counted in characters.
    pub column: u32,
    /// The offending bytes.
    pub span: Span,
    /// Headline: what was found (and, briefly, why it is wrong).
    pub message: Box<str>,
    /// Text under the carets: what was expected.
    pub label: Box<str>,
    /// Extra lines rendered as `= note: ...`.
    pub notes: Vec<String>,
    /// The text of the source line holding `span.start` (without its line break).
    pub source_line: Box<str>,
}

/// The error type of the format module (an alias of [`Diagnostic`] with `Severity::Error`).
pub type FormatError = Diagnostic;

impl Diagnostic {
    /// Builds a diagnostic for `span` of `text`, computing line, column and the source line.
    pub fn new(
        severity: Severity,
        kind: ErrorKind,
        file: &str,
        text: &[u8],
        span: Span,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        let start = span.start.min(text.len());
        let line_start = text[..start]
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |p| p + 1);
        let line_end = text[start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(text.len(), |p| start + p);
        let line = text[..line_start].iter().filter(|&&b| b == b'\n').count() + 1;
        let column = String::from_utf8_lossy(&text[line_start..start])
            .chars()
            .count()
            + 1;
        let mut src = &text[line_start..line_end];
        if let Some(s) = src.strip_suffix(b"\r") {
            src = s;
        }
        // A span may start past the line's text (at the `\r` of a `\r\n`, or
        // of a last line ending in `\r`, which the shown line leaves out).
        let end = span.end.clamp(start, (line_start + src.len()).max(start));
        let span = Span::new(start, end.max(start));
        Diagnostic {
            severity,
            kind,
            file: file.into(),
            line: u32::try_from(line).unwrap_or(u32::MAX),
            column: u32::try_from(column).unwrap_or(u32::MAX),
            span,
            message: message.into().into_boxed_str(),
            label: label.into().into_boxed_str(),
            notes: Vec::new(),
            source_line: String::from_utf8_lossy(src).into(),
        }
    }

    /// Adds a `= note:` line.
    pub fn with_note(mut self, note: impl Into<String>) -> Diagnostic {
        self.notes.push(note.into());
        self
    }

    /// True for `Severity::Error`.
    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }

    /// Renders the diagnostic in the rustc-like shape:
    ///
    /// ```text
    /// error: unknown variable `hux`
    ///  --> coffee.dat:12:9
    ///    |
    /// 12 |     huc (hux (yes (1.0)) (no (0.0)))
    ///    |          ^^^ expected a declared state or observation variable
    /// ```
    ///
    /// Tabs in the source line are shown as four spaces (the column number still counts a tab as one
    /// character).
    pub fn render(&self) -> String {
        let head = match self.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        let num = self.line.to_string();
        let pad = " ".repeat(num.len());
        let mut shown = String::new();
        let mut caret_pad = 0usize;
        let mut caret_len = 0usize;
        let width_of = |c: char| if c == '\t' { 4 } else { 1 };
        // Character index range of the span within the line.
        let col0 = (self.column as usize).saturating_sub(1);
        let span_chars = {
            let line_bytes = self.source_line.as_bytes();
            // Recompute the span length in characters, clipped to the line.
            let prefix_len: usize = self
                .source_line
                .chars()
                .take(col0)
                .map(char::len_utf8)
                .sum();
            let len_bytes =
                (self.span.end - self.span.start).min(line_bytes.len().saturating_sub(prefix_len));
            let tail = &self.source_line[prefix_len.min(self.source_line.len())..];
            let mut n = 0;
            let mut used = 0;
            for c in tail.chars() {
                if used >= len_bytes {
                    break;
                }
                used += c.len_utf8();
                n += 1;
            }
            n
        };
        for (i, c) in self.source_line.chars().enumerate() {
            let w = width_of(c);
            if i < col0 {
                caret_pad += w;
            } else if i < col0 + span_chars {
                caret_len += w;
            }
            if c == '\t' {
                shown.push_str("    ");
            } else {
                shown.push(c);
            }
        }
        let caret_len = caret_len.max(1);
        // Long lines (generated files, deep nesting): show a window around the span.
        const LEFT: usize = 40;
        const WIDTH: usize = 120;
        if shown.chars().count() > WIDTH && (caret_pad > LEFT + 3 || caret_pad + caret_len > WIDTH)
        {
            let skip = caret_pad.saturating_sub(LEFT);
            let keep = WIDTH.max(LEFT + caret_len.min(WIDTH));
            let body: String = shown.chars().skip(skip).take(keep).collect();
            let more = shown.chars().count() > skip + keep;
            shown = format!(
                "{}{body}{}",
                if skip > 0 { "..." } else { "" },
                if more { "..." } else { "" }
            );
            if skip > 0 {
                caret_pad = caret_pad - skip + 3;
            }
        }
        let caret_len = caret_len.min(WIDTH);
        let mut out = format!(
            "{head}: {}\n --> {}:{}:{}\n{pad} |\n{num} | {shown}\n{pad} | {}{}",
            self.message,
            self.file,
            self.line,
            self.column,
            " ".repeat(caret_pad),
            "^".repeat(caret_len)
        );
        if !self.label.is_empty() {
            out.push(' ');
            out.push_str(&self.label);
        }
        for n in &self.notes {
            out.push_str(&format!("\n{pad} = note: {n}"));
        }
        out
    }
}

/// A model file's name and bytes, used to build diagnostics.
#[derive(Debug, Clone, Copy)]
pub struct Source<'a> {
    /// File name shown in diagnostics.
    pub file: &'a str,
    /// The raw bytes.
    pub text: &'a [u8],
}

impl<'a> Source<'a> {
    /// An error diagnostic at `span`.
    pub fn error(
        &self,
        kind: ErrorKind,
        span: Span,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        Diagnostic::new(
            Severity::Error,
            kind,
            self.file,
            self.text,
            span,
            message,
            label,
        )
    }

    /// A warning diagnostic at `span`.
    pub fn warning(
        &self,
        kind: ErrorKind,
        span: Span,
        message: impl Into<String>,
        label: impl Into<String>,
    ) -> Diagnostic {
        Diagnostic::new(
            Severity::Warning,
            kind,
            self.file,
            self.text,
            span,
            message,
            label,
        )
    }

    /// "line:column" of a byte offset (for notes such as "opened at 3:5").
    pub fn line_col(&self, offset: usize) -> String {
        let d = Diagnostic::new(
            Severity::Error,
            ErrorKind::Io,
            "",
            self.text,
            Span::new(offset, offset),
            "",
            "",
        );
        format!("{}:{}", d.line, d.column)
    }
}

impl fmt::Display for Span {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}..{}", self.start, self.end)
    }
}
