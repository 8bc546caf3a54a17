"""The ROS 2 bridge: rmw_zenoh naming, CDR messages, body-frame drive laws, the bridge service."""
