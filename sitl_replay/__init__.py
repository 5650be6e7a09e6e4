"""sitl_replay: simulated F-16 kinematics streams (JSBSim), UDP replay, evaluation.

It encodes MAVLink on its own, not through ``companion.link``, so that a sign or
frame error cannot hide in a table both sides share.
"""
