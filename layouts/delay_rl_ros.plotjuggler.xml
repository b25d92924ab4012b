<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout for the bags delay_rl_ros records (bringup's record option, the
     recorder_node): load this layout, then open the bag's .mcap file (README, "Watching a run"). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="learning" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.25;0.25;0.25;0.25" count="4">
     <DockArea name="return per episode">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Dots">
       <range left="0" right="1" top="100" bottom="-100"/>
       <limitY/>
       <curve name="/learner/episode_return/data" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="steps in the goal region per episode">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Dots">
       <range left="0" right="1" top="60" bottom="0"/>
       <limitY/>
       <curve name="/learner/episode_goal_steps/data" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="control delay (s)">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="1" top="0.1" bottom="0"/>
       <limitY/>
       <curve name="/learner/control_delay/data" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="torques (N·m)">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="1" top="1.5" bottom="-1.5"/>
       <limitY/>
       <curve name="/command/joint1/effort" color="#9467bd"/>
       <curve name="/command/joint2/effort" color="#ff7f0e"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="arm" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.5;0.5" count="2">
     <DockArea name="joint angles (rad)">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="1" top="3.2" bottom="-3.2"/>
       <limitY/>
       <curve name="/joint_states/joint1/position" color="#1f77b4"/>
       <curve name="/joint_states/joint2/position" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="joint velocities (rad/s)">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="1" top="6.3" bottom="-6.3"/>
       <limitY/>
       <curve name="/joint_states/joint1/velocity" color="#1f77b4"/>
       <curve name="/joint_states/joint2/velocity" color="#ff7f0e"/>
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
