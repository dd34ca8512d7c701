<edges>
    <edge id="in" from="W" to="A" numLanes="2" speed="13.89"/>
    <edge id="mid" from="A" to="B" numLanes="1" speed="13.89"/>
    <edge id="up" from="A" to="N" numLanes="1" speed="16.67"/>
    <edge id="down" from="N" to="B" numLanes="1" speed="16.67"/>
    <edge id="out" from="B" to="E" numLanes="2" speed="13.89"/>
    <edge id="side" from="S" to="A" numLanes="1" speed="11.11"/>
</edges>
