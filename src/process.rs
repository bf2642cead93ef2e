//! Processes as the file system records them: a process id with the
//! process's start time, so that a lock or a staging directory left by a
//! killed run is told apart from one a live run holds, even when the
//! killed run's id has since been given to another process.
//!
//! The start time is field 22 of `/proc/<pid>/stat` (clock ticks after
//! boot), which the kernel never changes for a process. Where there is no
//! `/proc` (not Linux), every recorded owner counts as alive: armbond then
//! never removes what another run left, and says so in the lock's error.

use std::sync::OnceLock;

/// A process: its id and its start time (clock ticks after boot; 0 when
/// unknown, as in files written by armbond before start times were kept).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Owner {
    /// The process id.
    pub pid: u32,
    /// The start time, clock ticks after boot; 0 when not recorded.
    pub start: u64,
}

impl Owner {
    /// This process.
    pub fn this() -> Owner {
        static THIS: OnceLock<Owner> = OnceLock::new();
        *THIS.get_or_init(|| {
            let pid = std::process::id();
            Owner {
                pid,
                start: start_time(pid).unwrap_or(0),
            }
        })
    }

    /// The owner as written in a name or a lock file: `<pid>-<start>`.
    pub fn token(&self) -> String {
        format!("{}-{}", self.pid, self.start)
    }

    /// Reads [`Owner::token`]'s form, or a bare process id (start 0).
    pub fn parse(s: &str) -> Option<Owner> {
        let s = s.trim();
        let (pid, start) = match s.split_once('-') {
            Some((p, t)) => (p, t.parse().ok()?),
            None => (s, 0),
        };
        let pid: u32 = pid.parse().ok()?;
        (pid > 0).then_some(Owner { pid, start })
    }

    /// Whether the owner is still running: a process of that id exists
    /// and, where the start time was recorded, started then. Without
    /// `/proc` to ask, alive.
    pub fn is_alive(&self) -> bool {
        if !std::path::Path::new("/proc/self/stat").exists() {
            return true;
        }
        match start_time(self.pid) {
            None => false,
            Some(t) => self.start == 0 || t == self.start,
        }
    }
}

/// The start time of process `pid` (field 22 of `/proc/<pid>/stat`), or
/// `None` when there is no such process. The command name (field 2) is in
/// parentheses and may hold spaces and parentheses itself, so the fields
/// are counted from the last `)`.
pub fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 1..];
    // After the name: field 3 (state) is the first; field 22 the 20th.
    rest.split_whitespace().nth(19)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_alive_and_a_reused_id_is_not() {
        let me = Owner::this();
        assert!(me.start > 0, "{me:?}");
        assert!(me.is_alive());
        assert_eq!(Owner::parse(&me.token()), Some(me));
        // The same id with another start time: a process that has since
        // ended, its id now ours.
        let other = Owner {
            start: me.start + 1,
            ..me
        };
        assert!(!other.is_alive());
        // A bare id (an older lock file) is judged by the id alone.
        assert_eq!(Owner::parse(&me.pid.to_string()).map(|o| o.start), Some(0));
        assert!(Owner::parse(&me.pid.to_string()).unwrap().is_alive());
        assert_eq!(Owner::parse(""), None);
        assert_eq!(Owner::parse("0"), None);
        assert_eq!(Owner::parse("12-x"), None);
    }

    #[test]
    fn a_command_name_with_parentheses_and_spaces_does_not_shift_the_fields() {
        // A process named "a) 1 2 (b" (through a symlink to `sleep`): a
        // parser splitting at the first `)` or at spaces would read
        // another field as the start time.
        let dir = std::env::temp_dir().join(format!("armbond-stat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let exe = dir.join("a) 1 2 (b");
        let _ = std::fs::remove_file(&exe);
        std::os::unix::fs::symlink("/bin/sleep", &exe).unwrap();
        let mut child = std::process::Command::new(&exe).arg("5").spawn().unwrap();
        let pid = child.id();
        let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap();
        let started = start_time(pid);
        let _ = child.kill();
        let _ = child.wait();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(comm.trim(), "a) 1 2 (b");
        // Started after this test process, and told apart from it.
        let child = started.expect("a start time");
        assert!(child >= Owner::this().start, "{child}");
        assert!(!Owner { pid, start: child }.is_alive());
    }
}
