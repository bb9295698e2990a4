# Parameters of every node for the paper's experiment (section 4),
# lockstep on sim time, mr feedforward with physical theta.
# Generated from ff_snap_ros.core.loop.paper_setup() by
# ff_snap_ros.bringup.node_configs (see README "Running the nodes by hand").
# Use:  ros2 run ff_snap_ros <node> --ros-args --params-file paper_lockstep.yaml
trajectory_node:
  ros__parameters:
    a: 20.0
    d: 400000.0
    dwell: 0.3
    j: 2000.0
    joints: ["joint1"]
    moves: [0.05, -0.05]
    preview: 8
    quantize: false
    repeat: 1
    start_delay: 0.05
    substeps: 20
    sync: "measurement"
    ts: 0.005
    v: 0.5
plant_simulator_node:
  ros__parameters:
    autostart: true
    command_transient_local: true
    input_timeout: 10.0
    joints: ["joint1"]
    mode: "lockstep"
    model.k: [-1.0]
    model.m: 0.0004
    model.omega: [339.29200658769764]
    model.viscous: 0.0
    model.zeta: [0.01]
    options.coulomb: 0.0
    options.delay: false
    options.noise_std: 0.0
    options.quantization: 0.0
    options.saturation: 0.0
    options.seed: 0
    samples: 0
    substeps: 20
    ts: 0.005
feedback_node:
  ros__parameters:
    controller.alpha: 3.0
    controller.bandwidth: 8.0
    controller.beta: 5.0
    controller.lowpass: inf
    controller.lowpass_damping: 0.7
    controller.mass: 0.0004
    controller.notch: 0.0
    controller.notch_zeta_pole: 0.5
    controller.notch_zeta_zero: 0.02
    input_timeout: 10.0
    joints: ["joint1"]
    ts: 0.005
    use_feedforward: true
logger_node:
  ros__parameters:
    checkpoint_period: 5.0
    joints: ["joint1"]
    output_dir: "ff_snap_ros_runs"
    run_name: "mr"
    samples: 186
    substeps: 20
    ts: 0.005
feedforward_node:
  ros__parameters:
    differentiator: "mr"
    joints: ["joint1"]
    orders: [1, 2, 4]
    theta: [0.0, 0.0004, 3.474663362220089e-09]
    timed_output: false
    ts: 0.005
