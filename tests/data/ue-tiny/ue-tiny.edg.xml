<edges>
    <edge id="in" from="n0" to="n1" numLanes="2" speed="20"/>
    <edge id="a" from="n1" to="n5" numLanes="2" speed="30" priority="2" length="2000"/>
    <edge id="a2" from="n5" to="n2" numLanes="1" speed="30" priority="2" length="200"/>
    <edge id="b1" from="n1" to="n3" numLanes="2" speed="12" length="580"/>
    <edge id="b2" from="n3" to="n2" numLanes="2" speed="12" priority="1" length="580"/>
    <edge id="out" from="n2" to="n4" numLanes="3" speed="20"/>
</edges>
