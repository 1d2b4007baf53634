<mujoco model="slidebal_biped">
  <compiler angle="radian" inertiafromgeom="false"/>

  <option iterations="4" ls_iterations="8"/>

  <worldbody>
    <geom name="floor" size="5 5 0.1" type="plane"/>
    <camera name="side" quat="0.707107 0.707107 0 0" pos="0.3 -4 1"/>
    <light name="sun" pos="0 -2 4" dir="0 0.371391 -0.928477"/>
    <body name="stance_foot" pos="0 0 0.06825">
      <inertial pos="0.087 0 -0.034125" mass="1.0875" diaginertia="0.00126169 0.0173612 0.0173612"/>
      <joint name="root" type="free"/>
      <geom name="stance_foot_geom" size="0.048125 0.084875" pos="0.087 0 -0.034125" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
      <geom name="stance_sole" size="0.133 0.048125 0.034125" pos="0.087 0 -0.034125" type="box" contype="0" conaffinity="0" rgba="0.3 0.3 0.35 1"/>
      <geom name="stance_foot_contact0" size="0.005" pos="0.22 0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
      <geom name="stance_foot_contact1" size="0.005" pos="0.22 -0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
      <geom name="stance_foot_contact2" size="0.005" pos="-0.046 0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
      <geom name="stance_foot_contact3" size="0.005" pos="-0.046 -0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
      <body name="stance_shank">
        <inertial pos="0 0 0.244093" mass="3.4875" diaginertia="0.0589487 0.0589487 0.00435938"/>
        <joint name="stance_ankle_roll" range="-0.6 0.6" axis="1 0 0" limited="true"/>
        <joint name="stance_ankle_pitch" range="-0.8 0.8" axis="0 1 0" limited="true"/>
        <geom name="stance_shank_geom" size="0.05 0.21525" pos="0 0 0.21525" quat="0 1 0 0" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
        <body name="stance_thigh" pos="0 0 0.4305">
          <inertial pos="0 0 0.243101" mass="7.5" diaginertia="0.143838 0.143838 0.018375"/>
          <joint name="stance_knee" range="-0.05 2.4" axis="0 1 0" limited="true"/>
          <geom name="stance_thigh_geom" size="0.07 0.214375" pos="0 0 0.214375" quat="0 1 0 0" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
          <body name="torso" pos="0 0 0.42875">
            <inertial pos="0 -0.167125 0.315504" mass="50.85" diaginertia="3.17772 3.17772 0.572063"/>
            <joint name="stance_hip_flexion" range="-2 1.2" axis="0 1 0" limited="true"/>
            <joint name="stance_hip_adduction" range="-0.7 0.7" axis="1 0 0" limited="true"/>
            <joint name="stance_hip_rotation" range="-0.7 0.7" limited="true"/>
            <geom name="torso_geom" size="0.15 0.2268" pos="0 -0.167125 0.2772" quat="0 1 0 0" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
            <site name="pelvis" pos="0 -0.167125 0"/>
            <body name="swing_thigh" pos="0 -0.33425 0">
              <inertial pos="0 0 -0.185649" mass="7.5" diaginertia="0.143838 0.143838 0.018375"/>
              <joint name="swing_hip_flexion" range="-2 0.6" axis="0 1 0" limited="true"/>
              <joint name="swing_hip_adduction" range="-0.7 0.7" axis="1 0 0" limited="true"/>
              <joint name="swing_hip_rotation" range="-0.7 0.7" limited="true"/>
              <geom name="swing_thigh_geom" size="0.07 0.214375" pos="0 0 -0.214375" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
              <body name="swing_shank" pos="0 0 -0.42875">
                <inertial pos="0 0 -0.186407" mass="3.4875" diaginertia="0.0589487 0.0589487 0.00435938"/>
                <joint name="swing_knee" range="0 2.4" axis="0 1 0" limited="true"/>
                <geom name="swing_shank_geom" size="0.05 0.21525" pos="0 0 -0.21525" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
                <body name="swing_foot" pos="0 0 -0.4305">
                  <inertial pos="0.087 0 -0.034125" mass="1.0875" diaginertia="0.00126169 0.0173612 0.0173612"/>
                  <joint name="swing_ankle_pitch" range="-0.8 0.8" axis="0 1 0" limited="true"/>
                  <joint name="swing_ankle_roll" range="-0.6 0.6" axis="1 0 0" limited="true"/>
                  <geom name="swing_foot_geom" size="0.048125 0.084875" pos="0.087 0 -0.034125" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.7 0.6 0.5 1"/>
                  <geom name="swing_sole" size="0.133 0.048125 0.034125" pos="0.087 0 -0.034125" type="box" contype="0" conaffinity="0" rgba="0.3 0.3 0.35 1"/>
                  <geom name="swing_foot_contact0" size="0.005" pos="0.22 0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
                  <geom name="swing_foot_contact1" size="0.005" pos="0.22 -0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
                  <geom name="swing_foot_contact2" size="0.005" pos="-0.046 0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
                  <geom name="swing_foot_contact3" size="0.005" pos="-0.046 -0.048125 -0.06325" rgba="0.3 0.3 0.35 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <pair geom1="stance_thigh_geom" geom2="swing_thigh_geom" condim="1"/>
    <pair geom1="stance_thigh_geom" geom2="swing_shank_geom" condim="1"/>
    <pair geom1="stance_thigh_geom" geom2="swing_foot_geom" condim="1"/>
    <pair geom1="stance_shank_geom" geom2="swing_thigh_geom" condim="1"/>
    <pair geom1="stance_shank_geom" geom2="swing_shank_geom" condim="1"/>
    <pair geom1="stance_shank_geom" geom2="swing_foot_geom" condim="1"/>
    <pair geom1="stance_foot_geom" geom2="swing_thigh_geom" condim="1"/>
    <pair geom1="stance_foot_geom" geom2="swing_shank_geom" condim="1"/>
    <pair geom1="stance_foot_geom" geom2="swing_foot_geom" condim="1"/>
    <exclude body1="stance_foot" body2="swing_foot"/>
  </contact>

  <actuator>
    <general name="stance_ankle_roll" joint="stance_ankle_roll" ctrlrange="-80 80" ctrllimited="true"/>
    <general name="stance_ankle_pitch" joint="stance_ankle_pitch" ctrlrange="-150 150" ctrllimited="true"/>
    <general name="stance_knee" joint="stance_knee" ctrlrange="-200 200" ctrllimited="true"/>
    <general name="stance_hip_flexion" joint="stance_hip_flexion" ctrlrange="-200 200" ctrllimited="true"/>
    <general name="stance_hip_adduction" joint="stance_hip_adduction" ctrlrange="-150 150" ctrllimited="true"/>
    <general name="stance_hip_rotation" joint="stance_hip_rotation" ctrlrange="-60 60" ctrllimited="true"/>
    <general name="swing_hip_flexion" joint="swing_hip_flexion" ctrlrange="-200 200" ctrllimited="true"/>
    <general name="swing_hip_adduction" joint="swing_hip_adduction" ctrlrange="-150 150" ctrllimited="true"/>
    <general name="swing_hip_rotation" joint="swing_hip_rotation" ctrlrange="-60 60" ctrllimited="true"/>
    <general name="swing_knee" joint="swing_knee" ctrlrange="-200 200" ctrllimited="true"/>
    <general name="swing_ankle_pitch" joint="swing_ankle_pitch" ctrlrange="-150 150" ctrllimited="true"/>
    <general name="swing_ankle_roll" joint="swing_ankle_roll" ctrlrange="-80 80" ctrllimited="true"/>
  </actuator>
</mujoco>
