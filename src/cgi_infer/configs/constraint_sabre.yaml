# cgi tool config: the constraint sabre (paper section 5, figure 3b).
# The sabre attaches rigidly to the constrained object (hex key), so its own mocap pose
# is the object's pose and its force/torque sensor is mounted on the object.
# Every key is documented in docs/config.md; unknown keys are an error.

tool: constraint_sabre                # free text, copied into the report

object_pose_topic: /mocap/sabre/pose  # poses of the sabre = the object (PoseStamped, ...);
                                      # or {topic: /tf, parent: world, child: sabre}

sensors:                              # one entry per force/torque sensor ([] = kinematics only)
  - name: sabre                       # free text, unique; used in warnings and the summary
    wrench_topic: /ft/sabre/wrench    # WrenchStamped: sensor axes, torque about sensor origin
    body_pose_topic: object           # the word `object`: mounted rigidly on the object
    mount:                            # the sensor frame expressed in the object's frame
      translation: [0.0, 0.0, 0.05]   # sensor origin in the body frame, m
      rotation: [0.0, 0.0, 0.0, 1.0]  # sensor axes in the body frame, quaternion x, y, z, w
    wrench_sign: -1                   # +1: message = wrench the sensor applies to the object
                                      # -1: message = wrench the object applies to the sensor

thresholds:          # per constraint type: position (m), force (N), moment (N m); paper Table 3
  fixed_point:         {position: 0.0001, force: 1.0,  moment: 0.2}
  point_on_plane:      {position: 0.0005, force: 0.05, moment: 0.5}
  concentric_cylinder: {position: 0.002,  force: 0.02, moment: 0.01}
  planar:              {position: 0.001,  force: 1.0,  moment: 0.02}
  prismatic:           {position: 0.001,  force: 0.1,  moment: 0.001}
  axial_rotation:      {position: 0.01,   force: 0.02, moment: 0.2}

sync:                      # stream cleaning and synchronisation (all optional)
  max_gap_s: null          # gap: a step longer than max(0.05 s, 4 x the stream's median step); a number = absolute (s)
  wrench_lowpass_hz: null  # anti-alias cutoff (Hz) before resampling F/T; null = 0.4 x mocap rate
  velocity_window_s: 0.1   # Savitzky-Golay window (s) for linear and angular velocity
  velocity_polyorder: 2    # Savitzky-Golay polynomial order
  stamps: repair           # repair: sort + drop duplicate stamps (reported); reject: error

# segmentation: {}         # the recognizer's parameters; defaults apply (docs/config.md)
# inference: {}            # fitting options, e.g. {gravity: true}; defaults apply (docs/config.md)
