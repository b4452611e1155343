<!-- The cart-pole of timeless' Rust plant, in MuJoCo: a 1 kg cart on a frictionless slider, a
     uniform 1 m, 0.1 kg pole on a frictionless hinge (θ = 0 upright, θ > 0 leaning to +x),
     a force actuator on the cart clipped to ±30 N. -->
<mujoco model="cartpole">
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="0" armature="0"/>
      <geom name="cart" type="box" size="0.2 0.1 0.05" mass="1.0" contype="0" conaffinity="0"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0" armature="0"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 1.0" size="0.005" mass="0.1" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="slider" gear="1" ctrllimited="true" ctrlrange="-30 30"/>
  </actuator>
</mujoco>
