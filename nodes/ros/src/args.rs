//! A minimal `--key value` / `--flag` command-line reader for the node binaries (the nodes take
//! a handful of options; a full argument-parser crate is not worth its build time here).

use std::collections::BTreeMap;
use std::str::FromStr;

/// Command-line options, consumed as they are read; [`Args::finish`] rejects leftovers.
#[derive(Debug, Default)]
pub struct Args {
    values: BTreeMap<String, String>,
    flags: Vec<String>,
    positional: Vec<String>,
    usage: String,
}

/// A command-line problem, with the usage text.
#[derive(Debug, thiserror::Error)]
#[error("{problem}\n\n{usage}")]
pub struct ArgError {
    /// What is wrong.
    pub problem: String,
    /// How to call the program.
    pub usage: String,
}

impl Args {
    /// Parses `argv` (without the program name). Options are `--key value` or `--key=value`;
    /// names in `flags` take no value.
    pub fn parse(
        argv: impl IntoIterator<Item = String>,
        flags: &[&str],
        usage: &str,
    ) -> Result<Self, ArgError> {
        let mut a = Args {
            usage: usage.to_string(),
            ..Args::default()
        };
        let mut it = argv.into_iter();
        while let Some(arg) = it.next() {
            if arg == "-h" || arg == "--help" {
                return Err(a.err("help requested"));
            }
            if let Some(name) = arg.strip_prefix("--") {
                if let Some((k, v)) = name.split_once('=') {
                    a.values.insert(k.to_string(), v.to_string());
                } else if flags.contains(&name) {
                    a.flags.push(name.to_string());
                } else {
                    let v = it
                        .next()
                        .ok_or_else(|| a.err(&format!("--{name} needs a value")))?;
                    a.values.insert(name.to_string(), v);
                }
            } else {
                a.positional.push(arg);
            }
        }
        Ok(a)
    }

    /// Parses the process's arguments.
    pub fn from_env(flags: &[&str], usage: &str) -> Result<Self, ArgError> {
        Self::parse(std::env::args().skip(1), flags, usage)
    }

    fn err(&self, problem: &str) -> ArgError {
        ArgError {
            problem: problem.to_string(),
            usage: self.usage.clone(),
        }
    }

    /// Whether `--name` was given.
    pub fn flag(&mut self, name: &str) -> bool {
        let had = self.flags.iter().any(|f| f == name);
        self.flags.retain(|f| f != name);
        had
    }

    /// The text of `--name`, if given.
    pub fn opt(&mut self, name: &str) -> Option<String> {
        self.values.remove(name)
    }

    /// `--name` parsed, or `default`.
    pub fn get<T: FromStr>(&mut self, name: &str, default: T) -> Result<T, ArgError>
    where
        T::Err: std::fmt::Display,
    {
        match self.values.remove(name) {
            None => Ok(default),
            Some(v) => v
                .parse()
                .map_err(|e| self.err(&format!("--{name} {v:?}: {e}"))),
        }
    }

    /// `--name` parsed, required.
    pub fn required<T: FromStr>(&mut self, name: &str) -> Result<T, ArgError>
    where
        T::Err: std::fmt::Display,
    {
        let v = self
            .values
            .remove(name)
            .ok_or_else(|| self.err(&format!("--{name} is required")))?;
        v.parse()
            .map_err(|e| self.err(&format!("--{name} {v:?}: {e}")))
    }

    /// Positional arguments, taken.
    pub fn positional(&mut self) -> Vec<String> {
        std::mem::take(&mut self.positional)
    }

    /// Errors if any option was not consumed.
    pub fn finish(self) -> Result<(), ArgError> {
        let mut left: Vec<String> = self.values.keys().map(|k| format!("--{k}")).collect();
        left.extend(self.flags.iter().map(|f| format!("--{f}")));
        left.extend(self.positional.iter().cloned());
        if left.is_empty() {
            Ok(())
        } else {
            Err(self.err(&format!("unknown argument(s): {}", left.join(" "))))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Args {
        Args::parse(
            s.split_whitespace().map(String::from),
            &["lockstep"],
            "usage",
        )
        .unwrap()
    }

    #[test]
    fn values_flags_and_leftovers() {
        let mut a = parse("--rate 2000 --lockstep --rig=x.yaml pos");
        assert_eq!(a.get("rate", 1000.0).unwrap(), 2000.0);
        assert!(a.flag("lockstep"));
        assert_eq!(a.opt("rig").as_deref(), Some("x.yaml"));
        assert_eq!(a.get("missing", 5u32).unwrap(), 5);
        assert_eq!(a.positional(), vec!["pos".to_string()]);
        a.finish().unwrap();
        let mut a = parse("--rate abc --bogus 1");
        assert!(a
            .get("rate", 1.0f64)
            .unwrap_err()
            .problem
            .contains("--rate"));
        assert!(a.finish().unwrap_err().problem.contains("--bogus"));
    }
}
