<?xml version="1.0" encoding="UTF-8"?>
<!-- two-route: abstract TransRL two-route network (see README.md). Coordinates in metres. -->
<nodes>
    <node id="n_origin"  x="0.0"    y="0.0"    type="priority"/>
    <node id="n_shared"  x="300.0"  y="0.0"    type="priority"/>
    <node id="n_diverge" x="900.0"  y="0.0"    type="priority"/>
    <!-- lane drop 2 -> 1 on route 1: zipper merge -->
    <node id="n_drop"    x="1200.0" y="0.0"    type="zipper"/>
    <node id="n_bn_end"  x="1800.0" y="0.0"    type="priority"/>
    <node id="n_merge"   x="2100.0" y="0.0"    type="priority"/>
    <node id="n_dest"    x="2400.0" y="0.0"    type="priority"/>
    <node id="n_loc1"    x="1100.0" y="-400.0" type="priority"/>
    <node id="n_loc2"    x="1900.0" y="-400.0" type="priority"/>
</nodes>
