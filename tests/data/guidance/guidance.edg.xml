<edges>
    <edge id="in" from="n0" to="n1" numLanes="2" speed="20"/>
    <edge id="pre" from="n1" to="n2" numLanes="2" speed="20"/>
    <edge id="a" from="n2" to="n3" numLanes="1" speed="20" priority="2"/>
    <edge id="b1" from="n2" to="n4" numLanes="2" speed="12"/>
    <edge id="b2" from="n4" to="n3" numLanes="2" speed="12" priority="1"/>
    <edge id="out" from="n3" to="n5" numLanes="3" speed="20"/>
</edges>
