# The suite against a ros2_control robot with an effort forward_command_controller (a worked example).
#
# The robot side (e.g. a gz_ros2_control or MuJoCo simulation of the LWR, or lbr_fri_ros2_stack's LBR):
#   * joint_state_broadcaster publishes /joint_states;
#   * robot_state_publisher publishes the URDF, latched, on /robot_description;
#   * an effort forward_command_controller named effort_controller takes std_msgs/Float64MultiArray on
#     /effort_controller/commands, its `joints` in the order given below, e.g. in the controller manager's file:
#
#       controller_manager:
#         ros__parameters:
#           update_rate: 1000
#           effort_controller:
#             type: forward_command_controller/ForwardCommandController
#       effort_controller:
#         ros__parameters:
#           joints: [lwr_joint_1, lwr_joint_2, lwr_joint_3, lwr_joint_4, lwr_joint_5, lwr_joint_6, lwr_joint_7]
#           interface_name: effort
#
# Then, with this file:
#   ros2 run dcreact_ros momentum_observer --ros-args --params-file ros2_control_effort.yaml
#   ros2 run dcreact_ros collision_monitor --ros-args --params-file ros2_control_effort.yaml
#   ros2 run dcreact_ros reaction_controller --ros-args --params-file ros2_control_effort.yaml
#
# A simulation without gravity compensation in the hardware (Gazebo, MuJoCo): hardware_gravity_compensation false,
# the controller adds g(q). A robot that compensates gravity itself (the LWR's FRI, Franka): set it true.
# Tested as is against lwr_sim standing in for such a robot (test/integration/test_ros2_control_robot.py).
/**:
  ros__parameters:
    # The model from robot_state_publisher instead of a file; its joint names and frames.
    robot_description_topic: /robot_description
    ee_frame: lwr_flange
    base_frame: ""

reaction_controller:
  ros__parameters:
    command_format: float64_multiarray
    command_topic: /effort_controller/commands
    # The effort controller's `joints`, in its order ([] = the URDF's actuated joints, in URDF order).
    command_joints: [lwr_joint_1, lwr_joint_2, lwr_joint_3, lwr_joint_4, lwr_joint_5, lwr_joint_6, lwr_joint_7]
    hardware_gravity_compensation: false
    # A reaction on a detected collision, away from the contact force (direction [0, 0, 0]).
    trigger_on_collision: true
    strategy: projected_exact
