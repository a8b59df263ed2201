//! A failed command's error as its user reads it on stderr: the error and its causes, each
//! line cut to a readable length, since a parser's message may quote a hostile file's line
//! (200,000 brackets) whole.

use std::io::Write;
use std::process::ExitCode;

/// The longest line of an error printed whole, characters.
const LINE_CHARS: usize = 300;

/// `line` cut to [`LINE_CHARS`], saying how long it was.
fn cut(line: &str) -> String {
    match line.char_indices().nth(LINE_CHARS) {
        Some((at, _)) => format!("{}... (line cut: {} bytes)", &line[..at], line.len()),
        None => line.to_string(),
    }
}

/// The exit status of `program`'s `result`: success, or its error printed to stderr (as
/// `program: error: ...` and `  cause: ...` lines, each cut) and status 2. A closed pipe
/// (`vanspr check-log run7 | head`) is not an error.
pub fn exit_status(program: &str, result: anyhow::Result<()>) -> ExitCode {
    let Err(err) = result else {
        return ExitCode::SUCCESS;
    };
    if err.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    }) {
        return ExitCode::SUCCESS;
    }
    let mut text = format!("{program}: error: {err}\n");
    for cause in err.chain().skip(1) {
        text.push_str(&format!("  cause: {cause}\n"));
    }
    let cut: Vec<String> = text.lines().map(cut).collect();
    let _ = writeln!(std::io::stderr().lock(), "{}", cut.join("\n"));
    ExitCode::from(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_line_is_cut_and_says_so() {
        let line = "[".repeat(200_000);
        let shown = cut(&line);
        assert!(shown.len() < 400 && shown.ends_with("(line cut: 200000 bytes)"), "{shown}");
        assert_eq!(cut("short"), "short");
    }
}
