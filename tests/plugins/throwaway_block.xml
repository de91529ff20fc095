<!-- A throw-away task's one object: a small block lying on the tissue pad. Its pose comes from
     the scenario and is set through mujoco.MjSpec, which attaches the body to the scene
     with the prefix "throwaway_" (tests/plugins/throwaway_block.py). -->
<mujoco model="throwaway_block">
  <worldbody>
    <body name="block">
      <freejoint name="block_free"/>
      <geom name="block_geom" type="box" size="0.004 0.0015 0.0015" mass="0.001" rgba="0.85 0.55 0.1 1"
            contype="1" conaffinity="3" friction="0.8 0.01 0.001"/>
    </body>
  </worldbody>
</mujoco>
