//! Which encoding a policy file is written in: chosen by a `--format` option or
//! by the file's extension; read back by its content whatever its name.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// An encoding of a policy file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format {
    /// RON text: readable and diffable, for small policies (`.ron`).
    Ron,
    /// Binary, uncompressed (`.bin`).
    Bin,
    /// Binary, zstd-compressed (`.zst`): the default.
    Zst,
}

impl Format {
    /// The format of a file name without a known extension (`x.policy`):
    /// compressed binary, the smallest and, as it is read in one pass without
    /// parsing text, among the fastest to load (see the README).
    pub const DEFAULT: Format = Format::Zst;

    /// Every format, in the order of [`Format::name`]'s list.
    pub const ALL: [Format; 3] = [Format::Ron, Format::Bin, Format::Zst];

    /// The format a file called `path` is written in: by its extension
    /// (`.ron`, `.bin`, `.zst`, any case), else [`Format::DEFAULT`].
    pub fn for_path(path: &Path) -> Format {
        path.extension()
            .and_then(|e| e.to_str())
            .and_then(|e| e.to_ascii_lowercase().parse().ok())
            .unwrap_or(Format::DEFAULT)
    }

    /// The format's name, as `--format` takes it (also its extension).
    pub fn name(self) -> &'static str {
        match self {
            Format::Ron => "ron",
            Format::Bin => "bin",
            Format::Zst => "zst",
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Format, String> {
        Format::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| format!("unknown policy format `{s}` (expected ron, bin or zst)"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_extension() {
        let f = |p: &str| Format::for_path(Path::new(p));
        assert_eq!(f("x.ron"), Format::Ron);
        assert_eq!(f("dir.v2/x.RON"), Format::Ron);
        assert_eq!(f("x.bin"), Format::Bin);
        assert_eq!(f("x.policy.zst"), Format::Zst);
        assert_eq!(f("x.policy"), Format::DEFAULT);
        assert_eq!(f("x"), Format::DEFAULT);
        assert_eq!(f(".ron"), Format::DEFAULT, "a hidden file, no extension");
        for g in Format::ALL {
            assert_eq!(g.name().parse::<Format>(), Ok(g));
        }
        assert!("RON".parse::<Format>().is_err());
    }
}
