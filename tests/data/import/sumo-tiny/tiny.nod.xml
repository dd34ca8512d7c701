<nodes>
    <node id="W" x="-500" y="0" type="priority"/>
    <node id="A" x="0" y="0" type="traffic_light"/>
    <node id="B" x="1000" y="0" type="priority"/>
    <node id="E" x="1500" y="0" type="priority"/>
    <node id="N" x="500" y="400" type="priority"/>
    <node id="S" x="0" y="-500" type="priority"/>
</nodes>
