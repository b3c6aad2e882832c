"""ROS-free core: model, observer, detection, reaction laws, profiles, impedance and limits.

Imports only numpy and pinocchio, so it can be used in any controller without ROS.
"""
