"""The ROS side (docs/bridge.md): GridMap and nav_msgs/Path conversion, the tiling scheme for
maps over the message limit, the roslibpy client, the service's ROS link and the local
rosbridge v2 relay. Errors: bridge/errors.py."""
