<mujoco>
  <include file="/dev/zero"/>
</mujoco>
