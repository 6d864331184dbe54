<?xml version="1.0" encoding="UTF-8"?>
<!-- rfsea_ros: forces, errors against the load cell and the estimate's std per axis, for the
     bags rfsea replay writes (and live recordings); File > Load layout, then load the bag. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="axis x">
   <Container>
    <DockSplitter orientation="-" sizes="0.45;0.35;0.2" count="3">
     <DockArea name="x: forces [N]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/stage/x/load_cell/wrench/force/x" color="#2ca02c"/>
       <curve name="/stage/x/spring_force/wrench/force/x" color="#7f7f7f"/>
       <curve name="/stage/x/external_force/wrench/force/x" color="#1f77b4"/>
       <curve name="/stage/x/external_force_smoothed/wrench/force/x" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="x: error against the load cell [N]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/stage/x/estimate_error" color="#1f77b4"/>
       <curve name="/stage/x/spring_force_error" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="x: std of the estimate [N]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/stage/x/external_force_std/wrench/force/x" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab containers="1" tab_name="axis y">
   <Container>
    <DockSplitter orientation="-" sizes="0.45;0.35;0.2" count="3">
     <DockArea name="y: forces [N]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/stage/y/load_cell/wrench/force/y" color="#2ca02c"/>
       <curve name="/stage/y/spring_force/wrench/force/y" color="#7f7f7f"/>
       <curve name="/stage/y/external_force/wrench/force/y" color="#1f77b4"/>
       <curve name="/stage/y/external_force_smoothed/wrench/force/y" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="y: error against the load cell [N]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/stage/y/estimate_error" color="#1f77b4"/>
       <curve name="/stage/y/spring_force_error" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="y: std of the estimate [N]">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="-1"/>
       <limitY/>
       <curve name="/stage/y/external_force_std/wrench/force/y" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad ROS2 bags">
   <use_header_stamp value="true"/>
  </plugin>
 </Plugins>
 <customMathEquations>
  <snippet name="/stage/x/estimate_error">
   <global></global>
   <function>return value - v1</function>
   <linked_source>/stage/x/external_force/wrench/force/x</linked_source>
   <additional_sources>
    <v1>/stage/x/load_cell/wrench/force/x</v1>
   </additional_sources>
  </snippet>
  <snippet name="/stage/x/spring_force_error">
   <global></global>
   <function>return value - v1</function>
   <linked_source>/stage/x/spring_force/wrench/force/x</linked_source>
   <additional_sources>
    <v1>/stage/x/load_cell/wrench/force/x</v1>
   </additional_sources>
  </snippet>
  <snippet name="/stage/y/estimate_error">
   <global></global>
   <function>return value - v1</function>
   <linked_source>/stage/y/external_force/wrench/force/y</linked_source>
   <additional_sources>
    <v1>/stage/y/load_cell/wrench/force/y</v1>
   </additional_sources>
  </snippet>
  <snippet name="/stage/y/spring_force_error">
   <global></global>
   <function>return value - v1</function>
   <linked_source>/stage/y/spring_force/wrench/force/y</linked_source>
   <additional_sources>
    <v1>/stage/y/load_cell/wrench/force/y</v1>
   </additional_sources>
  </snippet>
 </customMathEquations>
 <snippets/>
</root>
