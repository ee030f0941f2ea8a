#![allow(dead_code)]
//! The rig emulator in a thread of the test, serving one link on a free loopback port.

use flexloop_rig::transport::{FdTransport, RigAddress, Transport};
use flexloop_sim::emulator::{emulate, EmulatorReport, EmulatorSettings};
use flexloop_sim::SimRig;
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// An emulator serving one link from a thread of the test.
pub struct Emulator {
    /// Where it listens.
    pub address: RigAddress,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<EmulatorReport>>,
}

impl Emulator {
    /// Serves `rig` with `settings` to the first host that connects.
    pub fn serve(rig: SimRig, settings: EmulatorSettings) -> Emulator {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let address = RigAddress::Tcp(listener.local_addr().unwrap().to_string());
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let (stream, _) = listener.accept().unwrap();
            stream.set_nodelay(true).unwrap();
            let mut link = FdTransport::new(stream);
            emulate(rig, settings, &mut link as &mut dyn Transport, &s).unwrap()
        });
        Emulator {
            address,
            stop,
            thread: Some(thread),
        }
    }

    /// Stops it (if the link is still up) and returns what it counted.
    pub fn report(mut self) -> EmulatorReport {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().unwrap().join().unwrap()
    }

    /// Waits until the host has closed the link and returns what it counted.
    pub fn join(mut self) -> EmulatorReport {
        self.thread.take().unwrap().join().unwrap()
    }
}
