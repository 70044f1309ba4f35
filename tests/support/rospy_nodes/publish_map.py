"""rospy node: publish one typed grid_map_msgs/GridMap, latched, from a JSON description.

    publish_map.py TOPIC SPEC_JSON

SPEC_JSON: {"resolution", "origin_x", "origin_y", "rows", "cols", "layers": {name: z}}
(and "frame_id", default "map") with
z as rows of heights, row 0 at min y (our convention); the node lays it out as grid_map
does (index (0, 0) at max x, max y, column-major). Prints "published" once a subscriber is
connected, then keeps the latched message up until SIGTERM.
"""

import json
import sys

import rospy
from grid_map_msgs.msg import GridMap
from std_msgs.msg import Float32MultiArray, MultiArrayDimension


def main():
    topic, spec_path = sys.argv[1], sys.argv[2]
    with open(spec_path) as f:
        spec = json.load(f)
    rows, cols, res = spec["rows"], spec["cols"], spec["resolution"]
    rospy.init_node("embank_test_excavator", anonymous=True)
    msg = GridMap()
    msg.info.header.stamp = rospy.Time.now()
    msg.info.header.frame_id = spec.get("frame_id", "map")
    msg.info.resolution = res
    msg.info.length_x = cols * res
    msg.info.length_y = rows * res
    msg.info.pose.position.x = spec["origin_x"] + cols * res / 2
    msg.info.pose.position.y = spec["origin_y"] + rows * res / 2
    msg.info.pose.orientation.w = 1.0
    for name, z in spec["layers"].items():
        array = Float32MultiArray()
        array.layout.dim = [
            MultiArrayDimension(label="column_index", size=rows, stride=rows * cols),
            MultiArrayDimension(label="row_index", size=cols, stride=cols),
        ]
        # data[j * cols + i] = M[i, j] = z[rows-1-j][cols-1-i]
        array.data = [z[rows - 1 - j][cols - 1 - i] for j in range(rows) for i in range(cols)]
        msg.layers.append(name)
        msg.data.append(array)
    msg.basic_layers = ["elevation"] if "elevation" in spec["layers"] else []
    pub = rospy.Publisher(topic, GridMap, queue_size=1, latch=True)
    pub.publish(msg)
    while not rospy.is_shutdown() and pub.get_num_connections() == 0:
        rospy.sleep(0.05)
    print("published", flush=True)
    rospy.spin()


if __name__ == "__main__":
    main()
