<?xml version="1.0" encoding="UTF-8"?>
<connections>
    <!-- node 5: arterial (1 lane) and off-ramp 4-5 (1 lane) each get their own lane of 5-7: no yielding -->
    <connection from="3_5" to="5_7" fromLane="0" toLane="0"/>
    <connection from="4_5" to="5_7" fromLane="0" toLane="1"/>
    <!-- node 6: freeway 3 lanes + on-ramp 7-6 -> 2-lane bottleneck 6-8 (zipper merges) -->
    <connection from="4_6" to="6_8" fromLane="0" toLane="0"/>
    <connection from="4_6" to="6_8" fromLane="1" toLane="1"/>
    <connection from="4_6" to="6_8" fromLane="2" toLane="1"/>
    <connection from="7_6" to="6_8" fromLane="0" toLane="0"/>
    <!-- node 9: both arterial lanes continue onto the 2-lane ramp 9-8 -->
    <connection from="7_9" to="9_8" fromLane="0" toLane="0"/>
    <connection from="7_9" to="9_8" fromLane="1" toLane="1"/>
</connections>
