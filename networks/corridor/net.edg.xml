<?xml version="1.0" encoding="UTF-8"?>
<!-- corridor edges: id = "from_to"; speeds m/s; lengths from node coordinates -->
<edges>
    <!-- origin 11: connector + access street to the freeway entrance -->
    <edge id="11_13" from="11" to="13" numLanes="2" speed="20.0" priority="3"/>
    <edge id="13_1"  from="13" to="1"  numLanes="2" speed="20.0" priority="3"/>
    <!-- origin 12: connector + access street to the arterial -->
    <edge id="12_14" from="12" to="14" numLanes="2" speed="15.0" priority="2"/>
    <edge id="14_3"  from="14" to="3"  numLanes="2" speed="15.0" priority="2"/>
    <!-- freeway -->
    <edge id="1_2"   from="1"  to="2"  numLanes="2" speed="29.0" priority="5"/>
    <edge id="2_4"   from="2"  to="4"  numLanes="3" speed="29.0" priority="5"/>
    <edge id="4_6"   from="4"  to="6"  numLanes="3" speed="29.0" priority="5"/>
    <edge id="6_8"   from="6"  to="8"  numLanes="2" speed="29.0" priority="5"/>
    <edge id="8_10"  from="8"  to="10" numLanes="4" speed="29.0" priority="5"/>
    <!-- arterial -->
    <edge id="3_5"   from="3"  to="5"  numLanes="1" speed="15.0" priority="3"/>
    <edge id="5_7"   from="5"  to="7"  numLanes="2" speed="15.0" priority="3"/>
    <edge id="7_9"   from="7"  to="9"  numLanes="2" speed="15.0" priority="3"/>
    <!-- ramps -->
    <edge id="3_2"   from="3"  to="2"  numLanes="1" speed="20.0" priority="2"/>
    <edge id="4_5"   from="4"  to="5"  numLanes="1" speed="20.0" priority="2"/>
    <edge id="7_6"   from="7"  to="6"  numLanes="1" speed="20.0" priority="2"/>
    <edge id="9_8"   from="9"  to="8"  numLanes="2" speed="20.0" priority="2"/>
    <!-- downtown distributor and destination link -->
    <edge id="10_16" from="10" to="16" numLanes="4" speed="20.0" priority="5"/>
    <edge id="16_15" from="16" to="15" numLanes="4" speed="20.0" priority="5"/>
</edges>
