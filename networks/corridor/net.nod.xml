<?xml version="1.0" encoding="UTF-8"?>
<!-- corridor: reconstructed 16-node / 18-link TransRL commuting corridor (see README.md). Coordinates in metres. -->
<nodes>
    <!-- origins, access streets -->
    <node id="11" x="-600.0" y="0.0"    type="priority"/>
    <node id="13" x="-300.0" y="0.0"    type="priority"/>
    <node id="12" x="-100.0" y="-400.0" type="priority"/>
    <node id="14" x="200.0"  y="-400.0" type="priority"/>
    <!-- freeway 1-2-4-6-8-10 -->
    <node id="1"  x="0.0"    y="0.0"    type="priority"/>
    <node id="2"  x="600.0"  y="0.0"    type="priority"/>
    <node id="4"  x="1200.0" y="0.0"    type="priority"/>
    <!-- 6: on-ramp merge + lane drop 3 -> 2 lanes onto the bottleneck link 6-8 -->
    <node id="6"  x="1800.0" y="0.0"    type="zipper"/>
    <node id="8"  x="2800.0" y="0.0"    type="priority"/>
    <node id="10" x="3400.0" y="0.0"    type="priority"/>
    <!-- arterial 3-5-7-9 -->
    <node id="3"  x="500.0"  y="-400.0" type="priority"/>
    <node id="5"  x="1300.0" y="-400.0" type="priority"/>
    <node id="7"  x="1700.0" y="-400.0" type="priority"/>
    <node id="9"  x="2700.0" y="-400.0" type="priority"/>
    <!-- downtown distributor and destination -->
    <node id="16" x="3700.0" y="0.0"    type="priority"/>
    <node id="15" x="4000.0" y="0.0"    type="priority"/>
</nodes>
