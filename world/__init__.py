"""The world side of tfa-swarm: ground truth, sensing and kinematics.

``world.sensing`` is shared by the batch simulator (``world.batch``) and the Zenoh world
service (``world.service``), so both sense exactly alike.
"""
