//! Results documents (`docs/results/NAME.md`): the figures a command measured, as Markdown,
//! headed by the command that wrote them, the machine and the date, so that no figure is copied
//! by hand and every one says where and when it was measured.

use super::{write_atomically, RecordError};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// Seconds in a day.
const SECONDS_PER_DAY: u64 = 86_400;

/// The machine a measurement ran on, as a results document names it.
#[derive(Debug, Clone, PartialEq)]
pub struct Machine {
    /// The processor's model name (`/proc/cpuinfo`), or `unknown processor`.
    pub processor: String,
    /// Logical cores available to the process.
    pub cores: usize,
    /// Main memory, GiB (`/proc/meminfo`), when known.
    pub memory_gib: Option<f64>,
}

impl Machine {
    /// The machine this process runs on.
    pub fn this() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let processor = cpuinfo
            .lines()
            .find_map(|l| l.strip_prefix("model name"))
            .and_then(|l| l.split_once(':'))
            .map_or("unknown processor".to_string(), |(_, m)| {
                m.trim().to_string()
            });
        let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
        let memory_gib = meminfo
            .lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|l| l.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
            .map(|kib| kib / (1024.0 * 1024.0));
        Machine {
            processor,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            memory_gib,
        }
    }

    /// One line: `2 cores of Intel Xeon …, 23.4 GiB`.
    pub fn describe(&self) -> String {
        let memory = self
            .memory_gib
            .map_or(String::new(), |m| format!(", {m:.1} GiB of memory"));
        format!("{} cores of {}{memory}", self.cores, self.processor)
    }
}

/// The UTC calendar date of `time` as `YYYY-MM-DD`.
pub fn utc_date(time: SystemTime) -> String {
    let days = time
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / SECONDS_PER_DAY) as i64;
    let (y, m, d) = civil_from_days(days);
    format!("{y:04}-{m:02}-{d:02}")
}

/// The proleptic Gregorian date of a count of days since 1970-01-01 (Howard Hinnant's
/// `civil_from_days`: eras of 400 years of 146 097 days, years starting in March).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097); // day of era, 0..=146 096
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365; // year of era
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100); // day of the year from 1 March
    let mp = (5 * doy + 2) / 153; // month from March, 0..=11
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// The header of a results document: the marker line naming the command, the title, and where
/// and when it was measured.
pub fn results_header(title: &str, command: &str, machine: &Machine, date: &str) -> String {
    format!(
        "<!-- written by: {command} -->\n# {title}\n\nWritten by `{command}` on {date} (UTC), on {}. \
         Run it again to measure anew; the file is replaced whole.\n\n",
        machine.describe()
    )
}

/// Writes `dir/NAME.md`: the header for `command` on this machine today, then `body`.
pub fn write_results(
    dir: &Path,
    name: &str,
    title: &str,
    command: &str,
    body: &str,
) -> Result<(), RecordError> {
    let header = results_header(
        title,
        command,
        &Machine::this(),
        &utc_date(SystemTime::now()),
    );
    let path = dir.join(format!("{name}.md"));
    write_atomically(&path, format!("{header}{body}").as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn dates_across_leap_years_and_centuries() {
        let at = |days: u64| utc_date(UNIX_EPOCH + Duration::from_secs(days * SECONDS_PER_DAY));
        assert_eq!(at(0), "1970-01-01");
        // 2000 is a leap year (divisible by 400): 29 February exists.
        assert_eq!(at(11_016), "2000-02-29");
        assert_eq!(at(11_017), "2000-03-01");
        // 2100 is not (divisible by 100, not 400).
        assert_eq!(at(47_540), "2100-02-28");
        assert_eq!(at(47_541), "2100-03-01");
        assert_eq!(at(20_805), "2026-12-18");
    }

    #[test]
    fn the_header_names_the_command_the_machine_and_the_date() {
        let m = Machine {
            processor: "Test CPU".into(),
            cores: 2,
            memory_gib: Some(23.4),
        };
        let h = results_header("Suite", "flexloop regress", &m, "2026-12-18");
        assert!(h.starts_with("<!-- written by: flexloop regress -->\n# Suite\n"));
        assert!(h.contains("on 2026-12-18 (UTC), on 2 cores of Test CPU, 23.4 GiB of memory."));
    }
}
