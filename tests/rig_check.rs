//! `flexloop rig check` against the emulator (`flexloop rig emulate`, a child process on
//! loopback): every row of the conformance run passes, with a stuck joint injected for the
//! fault row (the rows timed by the emulator's own periods are excused only after it counted
//! overruns twice: `common/rig.rs`); a rig that stops answering fails its rows and the exit
//! status, without a panic.
//! The QEMU firmware's run is in tests/firmware_qemu.rs.

mod common;
#[path = "common/rig.rs"]
mod rig_check;

use rig_check::{check_emulator, row, value, Emulator, EmulatorCheck};
use std::sync::Mutex;

/// One emulator at a time: each runs its physics in real time, and two at once on a 2-core
/// machine make both overrun their 1 ms periods.
static ONE_EMULATOR: Mutex<()> = Mutex::new(());

#[test]
fn the_emulator_passes_the_conformance_run() {
    let _one = ONE_EMULATOR.lock().unwrap_or_else(|e| e.into_inner());
    let t0 = std::time::Instant::now();
    let EmulatorCheck {
        report, excused, ..
    } = check_emulator();
    for r in report["rows"].as_array().unwrap() {
        if !excused.iter().any(|e| r["id"] == e.as_str()) {
            assert_eq!(r["status"], "pass", "{r}");
        }
    }
    // The emulated rig's figures (tests/rig_bridge.rs measures them from the rig's side): the
    // watchdog of 50 ms trips two 1 ms periods early at most, so after 48-50 ms of silence
    // (the bisection's last bracket is a sixteenth of 25 ms wide, 1.6 ms: from 46 ms); the
    // e-stop zeroes the reported current by the next physics step (1 ms).
    let (lo, hi) = (
        value(&report, "watchdog", "trip_lo_ms"),
        value(&report, "watchdog", "trip_hi_ms"),
    );
    if excused.iter().any(|e| e == "watchdog") {
        // Late by the emulator's overruns, but the outputs did go to zero.
        assert!(hi.is_finite() && hi <= 100.0, "{lo}..{hi}");
    } else {
        assert!(lo >= 46.0 && hi <= 50.0, "{lo}..{hi}");
    }
    assert!(value(&report, "estop", "estop_beyond_link_ms") <= 2.0);
    assert_eq!(report["rig"]["joints"].as_array().unwrap().len(), 4);
    if excused.iter().any(|e| e == "faults") {
        // An emulator that overran its periods twice may count the stuck joint's periods
        // late or not at all within the check's window: its figure is the emulator's lateness.
        println!("the stuck fault's figures excused after the emulator's measured overruns");
        return;
    }
    // The stuck joint's FAULT: at least the page's 50 periods after the step, sent once and
    // carried in the STATEs after (the figure says so; its lateness alone may be excused).
    let p = value(&report, "faults", "detect_periods");
    assert!(p >= 49.0, "{p}");
    let f = row(&report, "faults")["figure"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        f.contains("sent 1×")
            && f.contains("every STATE after: true")
            && f.contains("other faults: none"),
        "{f}"
    );
    assert!(row(&report, "faults")["figure"]
        .as_str()
        .unwrap()
        .contains("L1: FAULT Stuck"));
    println!(
        "rig check against the emulator: {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

#[test]
fn a_rig_that_stops_answering_fails_the_check_without_a_panic() {
    let _one = ONE_EMULATOR.lock().unwrap_or_else(|e| e.into_inner());
    // The emulator answers nothing 0.2 s after the first frame: in the middle of the rate.
    let emulator = Emulator::start(&["--stall-at", "0.2"]);
    let (status, report) = rig_check::rig_check(&emulator.address, &[]);
    drop(emulator);
    println!("{}", rig_check::table(&report));
    assert_eq!(status, 1, "{report}");
    assert_eq!(row(&report, "handshake")["status"], "pass");
    assert_eq!(row(&report, "rate")["status"], "fail");
    for id in ["watchdog", "estop", "estop_latch"] {
        let r = row(&report, id);
        assert_eq!(r["status"], "fail", "{r}");
        assert!(
            r["figure"].as_str().unwrap().contains("did not answer"),
            "{r}"
        );
    }
}
