<nodes>
    <node id="n0" x="0" y="0" type="priority"/>
    <node id="n1" x="300" y="0" type="priority"/>
    <node id="n5" x="700" y="0" type="priority"/>
    <node id="n2" x="800" y="0" type="priority"/>
    <node id="n3" x="550" y="250" type="priority"/>
    <node id="n4" x="1100" y="0" type="priority"/>
</nodes>
