<?xml version="1.0" encoding="UTF-8"?>
<!-- hand-made trips and a random flow for tiny.net.xml -->
<routes>
    <trip id="t0" depart="5" from="in" to="down"/>
    <trip id="t1" depart="400" from="in" to="down"/>
    <flow id="f_random" begin="0" end="900" probability="0.02" from="side" to="out"/>
</routes>
