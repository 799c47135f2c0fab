//! Printing a command's listing (a plan, one job per line) to stdout so that a reader who
//! stops early (`plan | head`) ends the listing quietly instead of the process panicking.

use std::io::{ErrorKind, Write};

/// Writes each line to stdout. A closed pipe ends the listing with success (the reader
/// has what it wanted); any other write error is returned.
pub fn print_lines<I, S>(lines: I) -> std::io::Result<()>
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let out = std::io::stdout();
    write_lines(&mut out.lock(), lines)
}

fn write_lines<W: Write, I, S>(w: &mut W, lines: I) -> std::io::Result<()>
where
    I: IntoIterator<Item = S>,
    S: AsRef<str>,
{
    let result = lines
        .into_iter()
        .try_for_each(|l| writeln!(w, "{}", l.as_ref()))
        .and_then(|()| w.flush());
    match result {
        Err(e) if e.kind() == ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Accepts `room` bytes, then fails every write with `kind`.
    struct Closing {
        room: usize,
        kind: ErrorKind,
        got: Vec<u8>,
    }

    impl Write for Closing {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.got.len() + buf.len() > self.room {
                return Err(self.kind.into());
            }
            self.got.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_pipe_ends_the_listing_and_other_errors_do_not_pass() {
        let lines = ["one", "two", "three"];
        let mut w = Closing {
            room: 8,
            kind: ErrorKind::BrokenPipe,
            got: Vec::new(),
        };
        assert!(write_lines(&mut w, lines).is_ok());
        assert_eq!(w.got, b"one\ntwo\n");
        let mut w = Closing {
            room: 8,
            kind: ErrorKind::StorageFull,
            got: Vec::new(),
        };
        assert_eq!(write_lines(&mut w, lines).unwrap_err().kind(), ErrorKind::StorageFull);
        let mut w = Closing {
            room: 100,
            kind: ErrorKind::BrokenPipe,
            got: Vec::new(),
        };
        assert!(write_lines(&mut w, lines).is_ok());
        assert_eq!(w.got, b"one\ntwo\nthree\n");
    }
}
