//! A failed command's error as its user reads it on stderr: the error and its causes, each
//! line cut to a readable length, since a parser's message may quote a hostile file's line
//! (200,000 brackets) whole.

use std::io::Write;
use std::process::ExitCode;

/// The longest line of an error printed whole, characters.
const LINE_CHARS: usize = 300;

/// The first `most_chars` characters of `text`, where it holds more.
fn head(text: &str, most_chars: usize) -> Option<&str> {
    text.char_indices()
        .nth(most_chars)
        .map(|(at, _)| &text[..at])
}

/// `text` cut to `most_chars` characters, saying how long it was (`what` names the text:
/// "line", "message").
pub fn cut(text: &str, most_chars: usize, what: &str) -> String {
    match head(text, most_chars) {
        Some(head) => format!("{head}... ({what} cut: {} bytes in all)", text.len()),
        None => text.to_string(),
    }
}

/// `text`, a field of a user's file, quoted for a message and cut to a readable length
/// (a 10 MB field is not echoed).
pub fn quoted(text: &str) -> String {
    const SHOWN: usize = 60;
    match head(text, SHOWN) {
        Some(head) => format!("{head:?}... ({} bytes)", text.len()),
        None => format!("{text:?}"),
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
    let cut: Vec<String> = text.lines().map(|l| cut(l, LINE_CHARS, "line")).collect();
    let _ = writeln!(std::io::stderr().lock(), "{}", cut.join("\n"));
    ExitCode::from(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_line_is_cut_and_says_so() {
        let line = "[".repeat(200_000);
        let shown = cut(&line, LINE_CHARS, "line");
        assert!(
            shown.len() < 400 && shown.ends_with("(line cut: 200000 bytes in all)"),
            "{shown}"
        );
        assert_eq!(cut("short", LINE_CHARS, "line"), "short");
    }
}
