<?xml version='1.0' encoding='UTF-8'?>
<!--
  PlotJuggler layout for a flexlink bag (namespace /flexlink): hub angle theta with the
  command theta_c, tip deflection, torque. PlotJuggler names JointState series
  <topic>/<joint name>/<field>; the joints are "hub" and "tip" (docs/ros_graph.md).
  PlotJuggler has no 3D view: for the bending link use config/foxglove_layout.json.
  Open: File -> Load layout, then load the bag's .mcap (docs/bags.md).
-->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="flexlink" containers="1">
   <Container>
    <DockSplitter orientation="-" count="3" sizes="0.34;0.33;0.33">
     <DockArea name="hub angle theta and command theta_c, rad">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="6" top="1.7" bottom="-0.1"/>
       <limitY/>
       <curve name="/flexlink/joint_states/hub/position" color="#1f77b4"/>
       <curve name="/flexlink/command/hub/position" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="tip deflection, m">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="6" top="0.03" bottom="-0.03"/>
       <limitY/>
       <curve name="/flexlink/joint_states/tip/position" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="torque, N m">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="6" top="0.4" bottom="-0.4"/>
       <limitY/>
       <curve name="/flexlink/joint_states/hub/effort" color="#9467bd"/>
       <curve name="/flexlink/effort_command/hub/effort" color="#ff7f0e"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
