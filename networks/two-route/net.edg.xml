<?xml version="1.0" encoding="UTF-8"?>
<!-- two-route edges; speeds in m/s, lengths from node coordinates -->
<edges>
    <!-- shared upstream section (origin edge + shared edge up to the diverge) -->
    <edge id="e_origin" from="n_origin"  to="n_shared"  numLanes="2" speed="30.0" priority="3"/>
    <edge id="e_shared" from="n_shared"  to="n_diverge" numLanes="2" speed="30.0" priority="3"/>
    <!-- route 1: fast main road with a 2->1 lane drop bottleneck (e_r1b) -->
    <edge id="e_r1a"    from="n_diverge" to="n_drop"    numLanes="2" speed="30.0" priority="3"/>
    <edge id="e_r1b"    from="n_drop"    to="n_bn_end"  numLanes="1" speed="30.0" priority="3"/>
    <edge id="e_r1c"    from="n_bn_end"  to="n_merge"   numLanes="1" speed="30.0" priority="3"/>
    <!-- route 2: slower local streets with ample capacity -->
    <edge id="e_r2a"    from="n_diverge" to="n_loc1"    numLanes="2" speed="15.0" priority="2"/>
    <edge id="e_r2b"    from="n_loc1"    to="n_loc2"    numLanes="2" speed="15.0" priority="2"/>
    <edge id="e_r2c"    from="n_loc2"    to="n_merge"   numLanes="2" speed="15.0" priority="2"/>
    <!-- downstream exit: 3 lanes = 1 (route 1) + 2 (route 2), no merge conflict -->
    <edge id="e_dest"   from="n_merge"   to="n_dest"    numLanes="3" speed="30.0" priority="3"/>
</edges>
