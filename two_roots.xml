<mujoco><worldbody>
  <body name="a"><joint name="ja" type="hinge"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>
  <body name="b" pos="1 0 0"><joint name="jb" type="hinge"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>
</worldbody><equality><connect body1="a" body2="b" anchor="1 0 0"/></equality></mujoco>