<mujoco>
  <include file="."/>
</mujoco>
