<launch>
  <!-- The browser lab's study mode (docs/browser.md "Study mode"): the paper's protocol run from the page, the
       participant logs written to `out` as `python -m dandelion.study run` writes them. Needs the haptics node
       (unless dry_run) and the bridge; sim.launch and lab.launch include it with study:=true. -->
  <arg name="out" default="$(env HOME)/.ros/dandelion_study" doc="directory of the participant logs (created if missing)"/>
  <arg name="dry_run" default="false" doc="true: nothing vibrates (the protocol runs, the logs are written)"/>
  <arg name="sweeps" default="2" doc="sweeps per trial, as `dandelion.study run --sweeps`"/>
  <arg name="haptics_yaml" default="$(find dandelion)/config/haptics.yaml"/>
  <node pkg="dandelion" type="study_web" name="study_web" output="screen">
    <param name="out" value="$(arg out)"/>
    <param name="dry_run" value="$(arg dry_run)"/>
    <param name="sweeps" value="$(arg sweeps)"/>
    <param name="config" value="$(arg haptics_yaml)"/>
  </node>
</launch>
