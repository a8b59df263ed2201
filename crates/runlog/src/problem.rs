//! A problem found in a log that does not stop it being used.

use std::fmt;
use std::path::{Path, PathBuf};

/// Something wrong with a log that does not stop it being used, with its location.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// The file.
    pub path: PathBuf,
    /// The 1-based line, where the problem is on one line.
    pub line: Option<u64>,
    /// What is wrong and what is done about it.
    pub message: String,
}

impl Problem {
    pub(crate) fn at(path: &Path, line: u64, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line: Some(line),
            message: readable(message.into()),
        }
    }

    pub(crate) fn file(path: &Path, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line: None,
            message: readable(message.into()),
        }
    }
}

/// The longest message kept whole, characters: a field of a hostile file quoted in a message
/// (10 MB of it) is cut, not echoed.
const MESSAGE_CHARS: usize = 600;

/// `message` cut to [`MESSAGE_CHARS`], saying how much was cut.
pub(crate) fn readable(message: String) -> String {
    vanspr_files::report::cut(&message, MESSAGE_CHARS, "message")
}

pub(crate) use vanspr_files::report::quoted;

/// How many problems of one kind in one file are listed one by one before the rest are
/// counted.
const LISTED_PER_KIND: usize = 5;

/// The problems of one kind in one file: how many, where the last listed one is among those
/// kept, and the first and last line of those not listed.
struct Repeats {
    count: usize,
    last_listed: usize,
    unlisted_lines: Option<(u64, u64)>,
}

/// `problems` with the repeats of each kind in each file (the same message but for its
/// numbers: a million duplicate rows) cut to the first [`LISTED_PER_KIND`], then one line
/// counting the rest and the lines they span. Order kept.
pub(crate) fn summarized(problems: Vec<Problem>) -> Vec<Problem> {
    let kind = |p: &Problem| {
        let shape: String = p
            .message
            .chars()
            .map(|c| if c.is_ascii_digit() { '#' } else { c })
            .collect();
        (p.path.clone(), shape)
    };
    let mut kinds: std::collections::HashMap<(PathBuf, String), Repeats> = Default::default();
    let mut kept = Vec::new();
    for problem in problems {
        let repeats = kinds.entry(kind(&problem)).or_insert(Repeats {
            count: 0,
            last_listed: 0,
            unlisted_lines: None,
        });
        repeats.count += 1;
        if repeats.count <= LISTED_PER_KIND {
            repeats.last_listed = kept.len();
            kept.push(problem);
        } else if let Some(line) = problem.line {
            let (first, last) = repeats.unlisted_lines.unwrap_or((line, line));
            repeats.unlisted_lines = Some((first.min(line), last.max(line)));
        }
    }
    let mut counts: Vec<(usize, Problem)> = kinds
        .into_iter()
        .filter(|(_, r)| r.count > LISTED_PER_KIND)
        .map(|((path, _), r)| {
            let span = r
                .unlisted_lines
                .map_or(String::new(), |(a, b)| format!(", lines {a} to {b}"));
            let message = format!(
                "... and {} more like the {LISTED_PER_KIND} above{span}",
                r.count - LISTED_PER_KIND
            );
            let line = None;
            (r.last_listed, Problem { path, line, message })
        })
        .collect();
    // Inserted from the back, so each position still points where it did.
    counts.sort_by_key(|(at, _)| std::cmp::Reverse(*at));
    for (at, count) in counts {
        kept.insert(at + 1, count);
    }
    kept
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: {}", self.path.display(), line, self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_are_counted_after_the_first_few_and_long_fields_are_cut() {
        let imu = Path::new("imu0/data.csv");
        let frames = Path::new("cam0/data.csv");
        let mut problems: Vec<Problem> = (2..1_000_002)
            .map(|line| Problem::at(imu, line, "duplicate row dropped"))
            .collect();
        problems.insert(3, Problem::file(frames, "2 frames are stamped after the IMU"));
        problems.push(Problem::at(imu, 7, "gyro 9.1 rad/s beyond range"));
        let summary: Vec<String> = summarized(problems).iter().map(|p| p.to_string()).collect();
        assert_eq!(summary.len(), 8, "{summary:#?}");
        assert_eq!(summary[0], "imu0/data.csv:2: duplicate row dropped");
        assert_eq!(summary[3], "cam0/data.csv: 2 frames are stamped after the IMU");
        assert_eq!(
            summary[6],
            "imu0/data.csv: ... and 999995 more like the 5 above, lines 7 to 1000001"
        );
        assert_eq!(summary[7], "imu0/data.csv:7: gyro 9.1 rad/s beyond range");

        let field = "x".repeat(10_000_000);
        let message = readable(format!("field `gyro`: {} is not a number", quoted(&field)));
        assert!(message.len() < 200, "{message}");
        assert!(message.contains("(10000000 bytes)"), "{message}");
        assert!(readable("y".repeat(5000)).ends_with("(message cut: 5000 bytes in all)"));
    }
}
