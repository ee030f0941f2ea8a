//! ROS 2 `sensor_msgs/msg/JointState` in little-endian CDR (XCDR1), as MCAP's `ros2msg`/`cdr`
//! channels carry it: a 4-byte encapsulation header `00 01 00 00`, then the fields, each
//! primitive aligned to its size counted from the byte after that header; a string is a `u32`
//! length counting its trailing NUL, the bytes and the NUL; a sequence is a `u32` count and its
//! elements (a `float64` sequence aligns to 8 only when it has elements).

/// The `ros2msg` schema text of `sensor_msgs/msg/JointState`, with the definitions it uses.
pub fn joint_state_schema() -> String {
    let rule = "=".repeat(80);
    format!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
         {rule}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
         {rule}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    )
}

/// A decoded `JointState`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointStateMsg {
    /// `header.stamp`, s.
    pub stamp: f64,
    /// `header.frame_id`.
    pub frame_id: String,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, rad.
    pub position: Vec<f64>,
    /// Velocities, rad/s.
    pub velocity: Vec<f64>,
    /// Efforts, N·m.
    pub effort: Vec<f64>,
}

struct Writer(Vec<u8>);

impl Writer {
    fn align(&mut self, n: usize) {
        while (self.0.len() - 4) % n != 0 {
            self.0.push(0);
        }
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        if !v.is_empty() {
            self.align(8);
        }
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
}

/// Encodes a `JointState`.
pub fn encode_joint_state(msg: &JointStateMsg) -> Vec<u8> {
    let mut w = Writer(vec![0, 1, 0, 0]);
    let (sec, nanosec) = split_stamp(msg.stamp);
    w.i32(sec);
    w.u32(nanosec);
    w.string(&msg.frame_id);
    w.u32(msg.name.len() as u32);
    for n in &msg.name {
        w.string(n);
    }
    w.f64s(&msg.position);
    w.f64s(&msg.velocity);
    w.f64s(&msg.effort);
    w.0
}

/// A stamp in seconds as ROS 2's `(sec, nanosec)`.
fn split_stamp(t: f64) -> (i32, u32) {
    let ns = (t * 1e9).round().max(0.0) as u64;
    ((ns / 1_000_000_000) as i32, (ns % 1_000_000_000) as u32)
}

/// What is wrong with a CDR message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CdrError {
    /// The message ends before a field.
    #[error("the message ends at byte {at} inside the field `{field}`")]
    Truncated {
        /// Byte offset.
        at: usize,
        /// The field being read.
        field: &'static str,
    },
    /// Not little-endian CDR.
    #[error("encapsulation {0:02x?} is not little-endian CDR (00 01)")]
    Encapsulation([u8; 2]),
    /// A string that is not UTF-8 or not NUL-terminated.
    #[error("the string in `{0}` is not NUL-terminated UTF-8")]
    BadString(&'static str),
}

struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn align(&mut self, n: usize) {
        while (self.at - 4) % n != 0 {
            self.at += 1;
        }
    }
    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self.at + n;
        let bytes = self
            .buf
            .get(self.at..end)
            .ok_or(CdrError::Truncated { at: self.at, field })?;
        self.at = end;
        Ok(bytes)
    }
    fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let len = self.u32(field)? as usize;
        if len == 0 {
            return Ok(String::new());
        }
        let b = self.take(len, field)?;
        match b.split_last() {
            Some((0, text)) => {
                String::from_utf8(text.to_vec()).map_err(|_| CdrError::BadString(field))
            }
            _ => Err(CdrError::BadString(field)),
        }
    }
    fn f64s(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.u32(field)? as usize;
        if n == 0 {
            return Ok(Vec::new());
        }
        self.align(8);
        let b = self.take(8 * n, field)?;
        Ok(b.chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }
}

/// Decodes a `JointState`.
pub fn decode_joint_state(buf: &[u8]) -> Result<JointStateMsg, CdrError> {
    let head = buf.get(..4).ok_or(CdrError::Truncated {
        at: 0,
        field: "encapsulation",
    })?;
    if head[0..2] != [0, 1] {
        return Err(CdrError::Encapsulation([head[0], head[1]]));
    }
    let mut r = Reader { buf, at: 4 };
    let sec = r.u32("header.stamp.sec")? as i32;
    let nanosec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?;
    let count = r.u32("name")? as usize;
    let mut name = Vec::with_capacity(count.min(1024));
    for _ in 0..count {
        name.push(r.string("name")?);
    }
    Ok(JointStateMsg {
        stamp: sec as f64 + nanosec as f64 * 1e-9,
        frame_id,
        name,
        position: r.f64s("position")?,
        velocity: r.f64s("velocity")?,
        effort: r.f64s("effort")?,
    })
}
