<nodes>
    <node id="n0" x="0" y="0" type="priority"/>
    <node id="n1" x="300" y="0" type="priority"/>
    <node id="n2" x="600" y="0" type="priority"/>
    <node id="n3" x="1100" y="0" type="priority"/>
    <node id="n4" x="850" y="250" type="priority"/>
    <node id="n5" x="1400" y="0" type="priority"/>
</nodes>
