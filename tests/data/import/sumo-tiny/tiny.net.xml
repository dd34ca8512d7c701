<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15T03:43:04.819374+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="tiny.nod.xml"/>
        <edge-files value="tiny.edg.xml"/>
    </input>

    <output>
        <output-file value="tiny.net.xml"/>
    </output>

    <junctions>
        <no-turnarounds value="true"/>
        <junctions.corner-detail value="0"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="500.00,500.00" convBoundary="0.00,0.00,2000.00,900.00" origBoundary="-500.00,-500.00,1500.00,400.00" projParameter="!"/>

    <edge id=":A_0" function="internal">
        <lane id=":A_0_0" index="0" speed="7.73" length="13.18" shape="501.60,489.60 502.07,493.45 503.48,496.20 505.83,497.85 509.12,498.40"/>
    </edge>
    <edge id=":A_1" function="internal">
        <lane id=":A_1_0" index="0" speed="11.87" length="15.75" shape="501.60,489.60 501.95,494.10 503.01,497.95 504.78,501.17 507.25,503.75"/>
    </edge>
    <edge id=":A_2" function="internal">
        <lane id=":A_2_0" index="0" speed="13.89" length="13.60" shape="496.00,495.20 500.20,495.70 503.22,496.80 505.91,497.90 509.12,498.40"/>
    </edge>
    <edge id=":A_3" function="internal">
        <lane id=":A_3_0" index="0" speed="13.25" length="12.85" shape="496.00,498.40 499.84,498.80 502.49,499.90 504.72,501.59 507.25,503.75"/>
    </edge>
    <edge id=":B_0" function="internal">
        <lane id=":B_0_0" index="0" speed="13.89" length="8.92" shape="1493.38,498.40 1495.87,497.90 1497.44,496.80 1499.00,495.70 1501.50,495.20"/>
    </edge>
    <edge id=":B_1" function="internal">
        <lane id=":B_1_0" index="0" speed="10.58" length="8.07" shape="1494.71,502.19 1496.50,500.57 1497.78,499.38 1499.22,498.65 1501.50,498.40"/>
    </edge>
    <edge id=":N_0" function="internal">
        <lane id=":N_0_0" index="0" speed="3.93" length="2.18" shape="999.00,897.15 999.50,897.45 1000.00,897.55 1000.50,897.45 1001.00,897.15"/>
    </edge>

    <edge id="down" from="N" to="B" priority="-1">
        <lane id="down_0" index="0" speed="16.67" length="632.25" shape="1001.00,897.15 1494.71,502.19"/>
    </edge>
    <edge id="in" from="W" to="A" priority="-1">
        <lane id="in_0" index="0" speed="13.89" length="496.00" shape="0.00,495.20 496.00,495.20"/>
        <lane id="in_1" index="1" speed="13.89" length="496.00" shape="0.00,498.40 496.00,498.40"/>
    </edge>
    <edge id="mid" from="A" to="B" priority="-1">
        <lane id="mid_0" index="0" speed="13.89" length="984.26" shape="509.12,498.40 1493.38,498.40"/>
    </edge>
    <edge id="out" from="B" to="E" priority="-1">
        <lane id="out_0" index="0" speed="13.89" length="498.50" shape="1501.50,495.20 2000.00,495.20"/>
        <lane id="out_1" index="1" speed="13.89" length="498.50" shape="1501.50,498.40 2000.00,498.40"/>
    </edge>
    <edge id="side" from="S" to="A" priority="-1">
        <lane id="side_0" index="0" speed="11.11" length="489.60" shape="501.60,0.00 501.60,489.60"/>
    </edge>
    <edge id="up" from="A" to="N" priority="-1">
        <lane id="up_0" index="0" speed="16.67" length="629.75" shape="507.25,503.75 999.00,897.15"/>
    </edge>

    <tlLogic id="A" type="static" programID="0" offset="0">
        <phase duration="42" state="GGrr"/>
        <phase duration="3"  state="yyrr"/>
        <phase duration="42" state="rrGG"/>
        <phase duration="3"  state="rryy"/>
    </tlLogic>

    <junction id="A" type="traffic_light" x="500.00" y="500.00" incLanes="side_0 in_0 in_1" intLanes=":A_0_0 :A_1_0 :A_2_0 :A_3_0" shape="506.25,505.00 508.25,502.50 509.12,500.00 509.12,496.80 503.20,489.60 500.00,489.60 496.00,493.60 496.00,500.00">
        <request index="0" response="0000" foes="0100" cont="0"/>
        <request index="1" response="0000" foes="1100" cont="0"/>
        <request index="2" response="0011" foes="0011" cont="0"/>
        <request index="3" response="0010" foes="0010" cont="0"/>
    </junction>
    <junction id="B" type="priority" x="1500.00" y="500.00" incLanes="mid_0 down_0" intLanes=":B_0_0 :B_1_0" shape="1501.50,500.00 1501.50,493.60 1493.38,496.80 1493.38,500.00 1493.71,500.94 1495.71,503.44">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="E" type="dead_end" x="2000.00" y="500.00" incLanes="out_0 out_1" intLanes="" shape="2000.00,493.60 2000.00,500.00"/>
    <junction id="N" type="priority" x="1000.00" y="900.00" incLanes="up_0" intLanes=":N_0_0" shape="1002.00,898.40 1000.00,895.90 998.00,898.40">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="S" type="dead_end" x="500.00" y="0.00" incLanes="" intLanes="" shape="500.00,0.00 503.20,0.00"/>
    <junction id="W" type="dead_end" x="0.00" y="500.00" incLanes="" intLanes="" shape="0.00,500.00 0.00,493.60"/>

    <connection from="down" to="out" fromLane="0" toLane="1" via=":B_1_0" dir="s" state="M"/>
    <connection from="in" to="mid" fromLane="0" toLane="0" via=":A_2_0" tl="A" linkIndex="2" dir="s" state="o"/>
    <connection from="in" to="up" fromLane="1" toLane="0" via=":A_3_0" tl="A" linkIndex="3" dir="L" state="o"/>
    <connection from="mid" to="out" fromLane="0" toLane="0" via=":B_0_0" dir="s" state="M"/>
    <connection from="side" to="mid" fromLane="0" toLane="0" via=":A_0_0" tl="A" linkIndex="0" dir="r" state="O"/>
    <connection from="side" to="up" fromLane="0" toLane="0" via=":A_1_0" tl="A" linkIndex="1" dir="R" state="O"/>
    <connection from="up" to="down" fromLane="0" toLane="0" via=":N_0_0" dir="r" state="M"/>

    <connection from=":A_0" to="mid" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":A_1" to="up" fromLane="0" toLane="0" dir="R" state="M"/>
    <connection from=":A_2" to="mid" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":A_3" to="up" fromLane="0" toLane="0" dir="L" state="M"/>
    <connection from=":B_0" to="out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_1" to="out" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":N_0" to="down" fromLane="0" toLane="0" dir="r" state="M"/>

</net>
