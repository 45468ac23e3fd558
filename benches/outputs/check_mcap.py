"""Read a bag flatsam wrote with the Python MCAP ROS 2 reader (an implementation independent of
flatsam's), decode every message from the schemas the file carries, and check what a ROS 2 tool
would rely on: the types per topic, stamps in order, header stamps equal to log times, the tf
tree map -> odom -> base_link -> laser, unit quaternions, the path and grid shapes.

    benches/outputs/setup.sh                      # once
    benches/outputs/.venv/bin/python benches/outputs/check_mcap.py BAG.mcap [--json]
"""
import json
import math
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

EXPECTED = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/trajectory": "nav_msgs/msg/Path",
    "/keyframes": "nav_msgs/msg/Path",
    "/map": "nav_msgs/msg/OccupancyGrid",
}


def stamp_ns(t):
    return t.sec * 1_000_000_000 + t.nanosec


def check(path):
    problems = []
    counts = {}
    last_time = {}
    frames = set()
    scans = paths = grid = None
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != "ros2":
            problems.append(f"profile {header.profile!r}, not ros2")
        for schema, channel, message, ros in reader.iter_decoded_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if EXPECTED.get(topic) != schema.name:
                problems.append(f"{topic}: schema {schema.name}")
            if message.log_time < last_time.get(topic, 0):
                problems.append(f"{topic}: log times go back")
            last_time[topic] = message.log_time
            if topic == "/scan":
                if stamp_ns(ros.header.stamp) != message.log_time:
                    problems.append("/scan: header stamp != log time")
                n = round((ros.angle_max - ros.angle_min) / ros.angle_increment) + 1
                if n != len(ros.ranges):
                    problems.append(f"/scan: {len(ros.ranges)} ranges for {n} bearings")
                scans = len(ros.ranges)
            elif topic in ("/tf", "/tf_static"):
                for t in ros.transforms:
                    frames.add((t.header.frame_id, t.child_frame_id))
                    q = t.transform.rotation
                    if abs(math.hypot(q.x, q.y, q.z, q.w) - 1) > 1e-9:
                        problems.append(f"{topic}: quaternion not unit")
            elif topic in ("/trajectory", "/keyframes"):
                paths = paths or {}
                paths[topic] = len(ros.poses)
                if ros.header.frame_id != "map":
                    problems.append(f"{topic}: frame {ros.header.frame_id}")
            elif topic == "/map":
                w, h = ros.info.width, ros.info.height
                if len(ros.data) != w * h:
                    problems.append(f"/map: {len(ros.data)} cells for {w}x{h}")
                if any(v < -1 or v > 100 for v in ros.data):
                    problems.append("/map: a cell outside -1..100")
                grid = {"width": w, "height": h, "resolution": ros.info.resolution}
    tree = {("map", "odom"), ("odom", "base_link"), ("base_link", "laser")}
    if frames != tree:
        problems.append(f"tf edges {sorted(frames)}")
    if counts.get("/tf") != counts.get("/scan"):
        problems.append("a /tf per /scan expected")
    return {
        "file": path,
        "messages": counts,
        "beams": scans,
        "paths": paths,
        "grid": grid,
        "problems": problems,
    }


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) != 1:
        sys.exit(__doc__)
    r = check(args[0])
    if "--json" in sys.argv:
        print(json.dumps(r))
    else:
        for k, v in r.items():
            print(f"{k:10} {v}")
    sys.exit(1 if r["problems"] else 0)


if __name__ == "__main__":
    main()
