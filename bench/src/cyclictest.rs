//! cyclictest (Debian's `rt-tests`) as the machine's floor: one SCHED_FIFO thread on one CPU,
//! woken on absolute 1 kHz deadlines, every wake-up latency printed (`-v -N`).

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use thiserror::Error;

/// How cyclictest is run: the same priority, CPU, interval and duration as the daemon.
#[derive(Debug, Clone, Copy)]
pub struct CyclictestRun {
    pub priority: u8,
    pub cpu: usize,
    pub interval_us: u64,
    pub duration: Duration,
    /// The PM QoS bound on idle-exit latency, µs, cyclictest holds on /dev/cpu_dma_latency
    /// while it runs (`--latency`); `None` holds none (`--laptop`).
    pub pm_qos_us: Option<u32>,
}

#[derive(Debug, Error)]
pub enum CyclictestError {
    #[error("cyclictest is not installed (Debian package rt-tests; deploy/bench/latency.sh installs it)")]
    NotInstalled,
    #[error("starting cyclictest: {0}")]
    Spawn(std::io::Error),
    #[error("cyclictest failed ({status}): {stderr}")]
    Failed { status: String, stderr: String },
    #[error("cyclictest line {line}: expected `thread: index: latency`, got {text:?}")]
    Parse { line: usize, text: String },
    #[error("cyclictest printed no wake-up latencies")]
    NoSamples,
}

/// What one run measured.
#[derive(Debug, Clone)]
pub struct CyclictestResult {
    /// Wake-up latency of every period, ns.
    pub latencies_ns: Vec<u64>,
    /// The `/dev/cpu_dma_latency` line cyclictest printed, if any.
    pub pm_qos: Option<String>,
}

impl CyclictestRun {
    pub fn args(&self) -> Vec<String> {
        [
            "-m".to_string(),
            "-q".into(),
            "-v".into(),
            "-N".into(),
            "-t".into(),
            "1".into(),
            "-p".into(),
            self.priority.to_string(),
            "-a".into(),
            self.cpu.to_string(),
            "-i".into(),
            self.interval_us.to_string(),
            "-D".into(),
            format!("{}s", self.duration.as_secs().max(1)),
            match self.pm_qos_us {
                Some(us) => format!("--latency={us}"),
                None => "--laptop".into(),
            },
        ]
        .into()
    }

    /// Runs `exe` (normally `cyclictest` on the PATH) to the end.
    pub fn run(&self, exe: &Path) -> Result<CyclictestResult, CyclictestError> {
        let out = Command::new(exe).args(self.args()).output().map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                CyclictestError::NotInstalled
            } else {
                CyclictestError::Spawn(e)
            }
        })?;
        if !out.status.success() {
            return Err(CyclictestError::Failed {
                status: out.status.to_string(),
                stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
            });
        }
        parse_verbose(&String::from_utf8_lossy(&out.stdout))
    }
}

/// Reads `-v -N` output: one `thread: index: latency_ns` line per wake-up among the banner and
/// summary lines.
pub fn parse_verbose(text: &str) -> Result<CyclictestResult, CyclictestError> {
    let mut latencies_ns = Vec::new();
    let mut pm_qos = None;
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.contains("cpu_dma_latency") {
            pm_qos = Some(trimmed.trim_start_matches("# ").to_string());
        }
        // Sample lines start with the thread number; banner and summary lines with a word.
        if !trimmed.starts_with(|c: char| c.is_ascii_digit()) {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(':').map(str::trim).collect();
        let parsed: Option<Vec<u64>> = fields.iter().map(|f| f.parse().ok()).collect();
        match parsed.as_deref() {
            Some([_thread, _index, latency]) => latencies_ns.push(*latency),
            _ => {
                return Err(CyclictestError::Parse {
                    line: i + 1,
                    text: line.to_string(),
                })
            }
        }
    }
    if latencies_ns.is_empty() {
        return Err(CyclictestError::NoSamples);
    }
    Ok(CyclictestResult {
        latencies_ns,
        pm_qos,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_samples_among_banner_and_summary() {
        let text = "Max CPUs = 2\nOnline CPUs = 2\nUsing 1 cpus.\n# /dev/cpu_dma_latency set to 0us\nThread 0 using cpu 1.\n       0:       0:   17694\n       0:       1:   19748\nT: 0 ( 1665) P:80 I:1000 C:      2 Min:  17694 Act:   19748 Avg:   18721 Max:   19748\n";
        let r = parse_verbose(text).unwrap();
        assert_eq!(r.latencies_ns, vec![17694, 19748]);
        assert_eq!(r.pm_qos.as_deref(), Some("/dev/cpu_dma_latency set to 0us"));
    }

    #[test]
    fn a_malformed_sample_line_is_named() {
        let err = parse_verbose("0: 1: x\n").unwrap_err();
        assert!(err.to_string().contains("line 1"), "{err}");
        assert!(matches!(
            parse_verbose("Max CPUs = 2\n"),
            Err(CyclictestError::NoSamples)
        ));
    }

    #[test]
    fn arguments_match_the_daemon_settings() {
        let run = CyclictestRun {
            priority: 80,
            cpu: 1,
            interval_us: 1000,
            duration: Duration::from_secs(60),
            pm_qos_us: Some(0),
        };
        let args = run.args().join(" ");
        assert_eq!(
            args,
            "-m -q -v -N -t 1 -p 80 -a 1 -i 1000 -D 60s --latency=0"
        );
        let without = CyclictestRun {
            pm_qos_us: None,
            ..run
        };
        assert!(without.args().join(" ").ends_with("-D 60s --laptop"));
    }
}
