"""The run log read as a ROS 2 tool reads it (tests/log_ros2.rs runs this with FLEXLOOP_PYTHON).

Arguments: RUN.mcap, the joints.csv exported from it, the expected joint names as a JSON list.
Prints a JSON object: `failures` (what is wrong, empty when nothing is), the ticks decoded per
channel and the largest difference between the rig's clock and the host's over the ticks, ns.

`/joint_states` and `/joint_commands` are decoded with mcap-ros2-support, from the ros2msg
schema the file carries (no flexloop code), and checked against the CSV export: the joint names,
`header.stamp` = the rig's time, log time = publish time = the host's time, monotone, and the
positions (velocities, efforts) to the bit. Every message of every channel has its publish time
equal to its log time (one clock), non-decreasing per channel. Every CDR channel carries the QoS
metadata rosbag2 reads (`offered_qos_profiles`, YAML), and a file claiming MCAP's `ros2` profile
must have every channel CDR with a ros2msg schema and that metadata.
"""

import csv
import json
import sys

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

path, csv_path, joints = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
failures = []


def fail(what):
    # The first few of a kind are enough to tell what is wrong.
    if len(failures) < 40:
        failures.append(what)


def ns(seconds):
    """Seconds as written in the CSV (the shortest form that reads back to the writer's f64) to
    nanoseconds, as the writer rounds them."""
    return round(float(seconds) * 1e9)


# rosbag2's names of each QoS policy (its YAML writes them by name) and the profile's keys.
POLICIES = {
    "history": {"system_default", "keep_last", "keep_all", "unknown"},
    "reliability": {"system_default", "reliable", "best_effort", "best_available", "unknown"},
    "durability": {"system_default", "transient_local", "volatile", "best_available", "unknown"},
    "liveliness": {"system_default", "automatic", "manual_by_topic", "best_available", "unknown"},
}
DURATIONS = {"deadline", "lifespan", "liveliness_lease_duration"}
PROFILE_KEYS = set(POLICIES) | DURATIONS | {"depth", "avoid_ros_namespace_conventions"}


def check_qos(topic, text):
    try:
        profiles = yaml.safe_load(text)
    except yaml.YAMLError as e:
        fail(f"{topic}: offered_qos_profiles is not YAML: {e}")
        return
    if not isinstance(profiles, list) or not profiles:
        fail(f"{topic}: offered_qos_profiles is not a non-empty list: {profiles!r}")
        return
    for p in profiles:
        if not isinstance(p, dict) or set(p) != PROFILE_KEYS:
            fail(f"{topic}: a QoS profile's keys {sorted(p) if isinstance(p, dict) else p!r}, "
                 f"expected {sorted(PROFILE_KEYS)}")
            continue
        for key, names in POLICIES.items():
            if p[key] not in names:
                fail(f"{topic}: QoS {key} {p[key]!r} is not one of {sorted(names)}")
        for key in DURATIONS:
            d = p[key]
            if not (isinstance(d, dict) and set(d) == {"sec", "nsec"}
                    and all(isinstance(d[k], int) and d[k] >= 0 for k in d)
                    and d["nsec"] < 1_000_000_000):
                fail(f"{topic}: QoS {key} {d!r} is not {{sec, nsec}}")
        if not (isinstance(p["depth"], int) and p["depth"] >= 0):
            fail(f"{topic}: QoS depth {p['depth']!r}")
        if not isinstance(p["avoid_ros_namespace_conventions"], bool):
            fail(f"{topic}: QoS avoid_ros_namespace_conventions "
                 f"{p['avoid_ros_namespace_conventions']!r}")


with open(csv_path, newline="") as f:
    rows = list(csv.DictReader(f))
n = len(joints)
if n == 0 or len(rows) % n:
    fail(f"{len(rows)} CSV rows for {n} joints")
ticks = [rows[k:k + n] for k in range(0, len(rows) - len(rows) % n, n)]

with open(path, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    header = reader.get_header()
    summary = reader.get_summary()
    channels = summary.channels.values()
    cdr = {c.topic for c in channels if c.message_encoding == "cdr"}
    if cdr != {"/joint_states", "/joint_commands"}:
        fail(f"the CDR channels are {sorted(cdr)}")
    for c in channels:
        schema = summary.schemas.get(c.schema_id)
        if c.message_encoding == "cdr":
            if schema is None or schema.encoding != "ros2msg" \
                    or schema.name != "sensor_msgs/msg/JointState":
                fail(f"{c.topic}: schema {schema and (schema.name, schema.encoding)}")
            if "offered_qos_profiles" not in c.metadata:
                fail(f"{c.topic}: no offered_qos_profiles metadata")
            else:
                check_qos(c.topic, c.metadata["offered_qos_profiles"])
        if header.profile == "ros2" and (
                c.message_encoding != "cdr" or schema is None or schema.encoding != "ros2msg"
                or "offered_qos_profiles" not in c.metadata):
            fail(f"the file claims the ros2 profile, but {c.topic} is "
                 f"{c.message_encoding}/{schema and schema.encoding} "
                 f"with metadata {sorted(c.metadata)}")

    # Every message of every channel, in file order: one clock, non-decreasing per channel.
    last = {}
    for _, channel, message in reader.iter_messages(log_time_order=False):
        if message.publish_time != message.log_time:
            fail(f"{channel.topic} #{message.sequence}: publish time {message.publish_time} ns "
                 f"is not its log time {message.log_time} ns")
        if message.log_time < last.get(channel.topic, 0):
            fail(f"{channel.topic} #{message.sequence}: log time {message.log_time} ns before "
                 f"the previous message's {last[channel.topic]} ns")
        last[channel.topic] = message.log_time

    decoded = {"/joint_states": [], "/joint_commands": []}
    for item in reader.iter_decoded_messages(topics=list(decoded), log_time_order=False):
        decoded[item.channel.topic].append((item.message, item.decoded_message))

offset = 0
for topic, messages in decoded.items():
    if len(messages) != len(ticks):
        fail(f"{topic}: {len(messages)} messages, the CSV has {len(ticks)} ticks")
    previous = -1
    for k, ((message, msg), rows_k) in enumerate(zip(messages, ticks)):
        at = f"{topic} tick {k}"
        if list(msg.name) != joints:
            fail(f"{at}: names {list(msg.name)}, expected {joints}")
        if [r["joint"] for r in rows_k] != joints:
            fail(f"{at}: the CSV's joints {[r['joint'] for r in rows_k]}")
        host, rig = ns(rows_k[0]["host_time_s"]), ns(rows_k[0]["rig_time_s"])
        offset = max(offset, abs(rig - host))
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        # 1 ns: both sides round the same f64 seconds to whole nanoseconds, Python's round()
        # to even on an exact tie, Rust's away from zero.
        if abs(stamp - rig) > 1:
            fail(f"{at}: header.stamp {stamp} ns, the CSV's rig time {rig} ns")
        if abs(message.log_time - host) > 1:
            fail(f"{at}: log time {message.log_time} ns, the CSV's host time {host} ns")
        if message.log_time <= previous:
            fail(f"{at}: log time {message.log_time} ns not after the previous tick's")
        previous = message.log_time
        if msg.header.frame_id != "":
            fail(f"{at}: frame_id {msg.header.frame_id!r}")
        # To the bit: the CSV prints each f64 in the shortest form that reads back to it.
        if topic == "/joint_states":
            for field, column in [("position", "position_rad"), ("velocity", "velocity_rad_s"),
                                  ("effort", "effort_nm")]:
                want = [float(r[column]) for r in rows_k]
                if list(getattr(msg, field)) != want:
                    fail(f"{at}: {field} {list(getattr(msg, field))}, the CSV's {want}")
        else:
            want = [float(r["command_rad"]) for r in rows_k]
            if list(msg.position) != want:
                fail(f"{at}: position {list(msg.position)}, the CSV's commands {want}")
            if list(msg.velocity) or list(msg.effort):
                fail(f"{at}: a command with velocities or efforts")

json.dump({
    "failures": failures,
    "ticks": {topic: len(m) for topic, m in decoded.items()},
    "csv_ticks": len(ticks),
    "profile": header.profile,
    "max_clock_offset_ns": offset,
}, sys.stdout)
