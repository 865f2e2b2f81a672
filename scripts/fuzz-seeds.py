#!/usr/bin/env python3
"""Small seeds for the `dataflash` and `ulog` fuzz targets, cut from the
real fixtures (tests/data/real/logs/): only the messages the readers use —
the definitions of the magnetometer, IMU and GPS messages (and the types
they nest), the compass and board parameters, a few records of each — so
that a seed is a few kilobytes and a campaign run with `-max_len=4096`
still reaches the whole reader (a fixture cut at 4096 bytes holds only
definitions). Writes fuzz/corpus/{dataflash,ulog}/seed-reduced-*.

    python3 scripts/fuzz-seeds.py
"""
import struct
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOGS = ROOT / "tests/data/real/logs"


def dataflash(data: bytes) -> bytes:
    """The DataFlash fixture reduced: FMT of the messages kept, then those
    messages (PARM of the compass and AHRS, MAG*, IMU, GPS, MSG, units)."""
    keep = {"FMT", "PARM", "MAG", "MAG2", "MAG3", "IMU", "GPS", "FMTU", "UNIT", "MULT", "MSG"}
    lengths = {0x80: 89}
    names = {0x80: "FMT"}
    out = bytearray()
    count = {}
    pos = 0
    while pos + 3 <= len(data):
        if data[pos] != 0xA3 or data[pos + 1] != 0x95 or data[pos + 2] not in lengths:
            pos += 1
            continue
        t = data[pos + 2]
        msg = data[pos:pos + lengths[t]]
        if len(msg) < lengths[t]:
            break
        pos += lengths[t]
        if t == 0x80:
            ty, ln = msg[3], msg[4]
            name = msg[5:9].rstrip(b"\0").decode("latin-1")
            lengths[ty] = ln
            names[ty] = name
            if name in keep:
                out += msg
            continue
        name = names[t]
        if name not in keep:
            continue
        if name == "PARM":
            pname = msg[3 + 8:3 + 8 + 16].rstrip(b"\0").decode("latin-1")
            if not pname.startswith(("COMPASS_", "AHRS_")):
                continue
        count[name] = count.get(name, 0) + 1
        limit = {"IMU": 12, "GPS": 2, "MSG": 1, "MAG": 6, "MAG2": 6, "MAG3": 6}.get(name, 10_000)
        if count[name] <= limit:
            out += msg
    return bytes(out)


PRIMS = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
         "uint64_t", "float", "double", "bool", "char"}


def ulog(data: bytes, topics, per_topic=4) -> bytes:
    """The ULog fixture reduced: the header, the formats of `topics` and
    the types they nest, the compass and board parameters, the system
    information, the subscriptions of `topics` and `per_topic` data
    messages of each."""
    msgs = []
    pos = 16
    while pos + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, pos)
        body = data[pos + 3:pos + 3 + size]
        if len(body) < size:
            break
        msgs.append((chr(kind), body, data[pos:pos + 3 + size]))
        pos += 3 + size
    formats = {}
    for k, body, _ in msgs:
        if k == "F":
            text = body.decode("latin-1")
            name, _, fields = text.partition(":")
            formats[name] = [f.split(" ")[0].split("[")[0] for f in fields.split(";") if f]
    needed = set()
    stack = [t for t in topics if t in formats]
    while stack:
        t = stack.pop()
        if t in needed:
            continue
        needed.add(t)
        stack += [f for f in formats.get(t, []) if f not in PRIMS and f in formats]
    out = bytearray(data[:16])
    ids = {}
    sent = {}
    for k, body, raw in msgs:
        if k in "BF" and (k == "B" or body.decode("latin-1").partition(":")[0] in needed):
            out += raw
        elif k == "I":
            key = body[1:1 + body[0]].decode("latin-1")
            if key.split(" ")[-1] in ("sys_name", "ver_sw"):
                out += raw
        elif k == "P":
            key = body[1:1 + body[0]].decode("latin-1").split(" ")[-1]
            if key.startswith(("CAL_MAG", "SENS_BOARD")):
                out += raw
        elif k == "A":
            name = body[3:].decode("latin-1")
            if name in topics:
                ids[struct.unpack_from("<H", body, 1)[0]] = name
                out += raw
        elif k == "D":
            mid = struct.unpack_from("<H", body, 0)[0]
            if mid in ids and sent.get(mid, 0) < per_topic:
                sent[mid] = sent.get(mid, 0) + 1
                out += raw
    return bytes(out)


def main():
    df = dataflash((LOGS / "ardupilot_test.BIN").read_bytes())
    d = ROOT / "fuzz/corpus/dataflash"
    (d / "seed-reduced-ardupilot_test").write_bytes(df)
    u = (LOGS / "px4_sample_log_small.ulg").read_bytes()
    d = ROOT / "fuzz/corpus/ulog"
    sets = {
        "sensor_mag": ["sensor_mag", "sensor_accel", "sensor_gyro"],
        "vehicle_magnetometer": ["vehicle_magnetometer", "sensor_combined", "vehicle_gps_position"],
        "sensor_combined": ["sensor_combined"],
    }
    for tag, topics in sets.items():
        (d / f"seed-reduced-{tag}").write_bytes(ulog(u, topics))
    for p in sorted(ROOT.glob("fuzz/corpus/*/seed-reduced-*")):
        print(p.relative_to(ROOT), p.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
