# cgi tool config: a wide CSV recorded without a config of its own (docs/format.md, "Wide
# CSV"). `cgi infer` uses it for a wide CSV when neither --config / --tool nor
# <stem>.yaml beside the file is given. The CSV holds synchronised object samples: its
# wrench columns (fx..mz, if any) are already the wrench applied to the object (world
# axes, about the object origin), so no sensor is configured; without wrench columns the
# recording is kinematics only. The topic keys are unused for a wide CSV.

tool: wide_csv                        # copied into the report

object_pose_topic: object             # unused: a wide CSV has one table, no topics

sensors: []                           # the wrench columns are the object wrench as is

thresholds:          # per constraint type: position (m), force (N), moment (N m); paper Table 3
  fixed_point:         {position: 0.0001, force: 1.0,  moment: 0.2}
  point_on_plane:      {position: 0.0005, force: 0.05, moment: 0.5}
  concentric_cylinder: {position: 0.002,  force: 0.02, moment: 0.01}
  planar:              {position: 0.001,  force: 1.0,  moment: 0.02}
  prismatic:           {position: 0.001,  force: 0.1,  moment: 0.001}
  axial_rotation:      {position: 0.01,   force: 0.02, moment: 0.2}
