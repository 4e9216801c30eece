# cgi tool config: the instrumented tongs (paper section 5, figure 3a).
# The tongs grasp the object, so the object carries its own mocap markers, and each
# tongs arm carries one force/torque sensor and is tracked separately. The wrenches of
# both sensors are transformed to the object and summed: the pinch between the arms
# cancels. Every key is documented in docs/config.md; unknown keys are an error.

tool: instrumented_tongs              # free text, copied into the report

object_pose_topic: /mocap/object/pose # poses of the manipulated object (PoseStamped, ...);
                                      # or {topic: /tf, parent: world, child: object}

sensors:                              # one entry per force/torque sensor ([] = kinematics only)
  - name: left                        # free text, unique; used in warnings and the summary
    wrench_topic: /ft/left/wrench     # WrenchStamped: sensor axes, torque about sensor origin
    body_pose_topic: /mocap/tongs_left/pose   # tracked body the sensor is mounted on
                                              # (the word `object` = rigidly on the object)
    mount:                            # the sensor frame expressed in that body's frame
      translation: [0.0, 0.02, 0.15]  # sensor origin in the body frame, m
      rotation: [0.0, 0.0, 0.0, 1.0]  # sensor axes in the body frame, quaternion x, y, z, w
    wrench_sign: 1                    # +1: message = wrench the sensor applies to the object
                                      # -1: message = wrench the object applies to the sensor
  - name: right
    wrench_topic: /ft/right/wrench
    body_pose_topic: /mocap/tongs_right/pose
    mount:
      translation: [0.0, -0.02, 0.15] # m
      rotation: [1.0, 0.0, 0.0, 0.0]  # x, y, z, w: 180 degrees about the body x axis
    wrench_sign: 1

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
