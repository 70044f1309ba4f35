"""rospy node: record typed tf2_msgs/TFMessage on /tf_static as JSON lines (Debian's python3).

    receive_tf.py OUT

Each line of OUT is one message: {"type", "transforms": [{"parent", "child", "translation",
"rotation"}]} as the typed rospy object saw it. Prints "ready" once subscribed; ends on
SIGTERM.
"""

import json
import sys

import rospy
from tf2_msgs.msg import TFMessage


def on_tf(out, msg):
    transforms = [
        {
            "parent": t.header.frame_id,
            "child": t.child_frame_id,
            "translation": [
                t.transform.translation.x,
                t.transform.translation.y,
                t.transform.translation.z,
            ],
            "rotation": [
                t.transform.rotation.x,
                t.transform.rotation.y,
                t.transform.rotation.z,
                t.transform.rotation.w,
            ],
        }
        for t in msg.transforms
    ]
    out.write(json.dumps({"type": msg._type, "transforms": transforms}) + "\n")
    out.flush()


def main():
    out_path = sys.argv[1]
    rospy.init_node("embank_test_tf_receiver", anonymous=True, disable_signals=False)
    with open(out_path, "a") as out:
        rospy.Subscriber("/tf_static", TFMessage, lambda m: on_tf(out, m), queue_size=None)
        print("ready", flush=True)
        rospy.spin()


if __name__ == "__main__":
    main()
