<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on qua 13 mar 2019 00:21:37 -03 by Netedit Version 0.32.0
<?xml version="1.0" encoding="UTF-8"?>

<configuration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <sumo-net-file value="nets/2x2grid/2x2.net.xml"/>
    </input>

    <output>
        <output-file value="nets/2x2grid/2x2.net.xml"/>
    </output>

    <processing>
        <no-turnarounds value="true"/>
        <offset.disable-normalization value="true"/>
        <lefthand value="false"/>
        <junctions.corner-detail value="0"/>
        <rectangular-lane-cut value="false"/>
        <walkingareas value="false"/>
    </processing>

</configuration>
-->

<net version="0.27" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="-1850.00,-2900.00" convBoundary="150.00,300.00,600.00,750.00" origBoundary="1850.00,2900.00,2600.00,3650.00" projParameter="!"/>

    <edge id=":1_0" function="internal">
        <lane id=":1_0_0" index="0" speed="13.89" length="5.00" shape="295.05,608.05 294.86,606.69 294.28,605.73 293.31,605.14 291.95,604.95"/>
    </edge>
    <edge id=":1_1" function="internal">
        <lane id=":1_1_0" index="0" speed="13.89" length="16.10" shape="295.05,608.05 295.05,591.95"/>
    </edge>
    <edge id=":1_2" function="internal">
        <lane id=":1_2_0" index="0" speed="13.89" length="15.64" shape="298.35,608.05 298.96,603.81 300.78,600.77 303.81,598.96 308.05,598.35"/>
    </edge>
    <edge id=":1_3" function="internal">
        <lane id=":1_3_0" index="0" speed="13.89" length="5.00" shape="308.05,604.95 306.69,605.14 305.73,605.73 305.14,606.69 304.95,608.05"/>
    </edge>
    <edge id=":1_4" function="internal">
        <lane id=":1_4_0" index="0" speed="13.89" length="16.10" shape="308.05,604.95 291.95,604.95"/>
    </edge>
    <edge id=":1_5" function="internal">
        <lane id=":1_5_0" index="0" speed="13.89" length="15.64" shape="308.05,601.65 303.81,601.04 300.77,599.22 298.96,596.19 298.35,591.95"/>
    </edge>
    <edge id=":1_6" function="internal">
        <lane id=":1_6_0" index="0" speed="13.89" length="5.00" shape="304.95,591.95 305.14,593.31 305.72,594.27 306.69,594.86 308.05,595.05"/>
    </edge>
    <edge id=":1_7" function="internal">
        <lane id=":1_7_0" index="0" speed="13.89" length="16.10" shape="304.95,591.95 304.95,608.05"/>
    </edge>
    <edge id=":1_8" function="internal">
        <lane id=":1_8_0" index="0" speed="13.89" length="15.64" shape="301.65,591.95 301.04,596.19 299.22,599.23 296.19,601.04 291.95,601.65"/>
    </edge>
    <edge id=":1_9" function="internal">
        <lane id=":1_9_0" index="0" speed="13.89" length="5.00" shape="291.95,595.05 293.31,594.86 294.27,594.27 294.86,593.31 295.05,591.95"/>
    </edge>
    <edge id=":1_10" function="internal">
        <lane id=":1_10_0" index="0" speed="13.89" length="16.10" shape="291.95,595.05 308.05,595.05"/>
    </edge>
    <edge id=":1_11" function="internal">
        <lane id=":1_11_0" index="0" speed="13.89" length="15.64" shape="291.95,598.35 296.19,598.96 299.23,600.78 301.04,603.81 301.65,608.05"/>
    </edge>
    <edge id=":2_0" function="internal">
        <lane id=":2_0_0" index="0" speed="13.89" length="5.00" shape="445.05,608.05 444.86,606.69 444.28,605.73 443.31,605.14 441.95,604.95"/>
    </edge>
    <edge id=":2_1" function="internal">
        <lane id=":2_1_0" index="0" speed="13.89" length="16.10" shape="445.05,608.05 445.05,591.95"/>
    </edge>
    <edge id=":2_2" function="internal">
        <lane id=":2_2_0" index="0" speed="13.89" length="15.64" shape="448.35,608.05 448.96,603.81 450.78,600.77 453.81,598.96 458.05,598.35"/>
    </edge>
    <edge id=":2_3" function="internal">
        <lane id=":2_3_0" index="0" speed="13.89" length="5.00" shape="458.05,604.95 456.69,605.14 455.73,605.73 455.14,606.69 454.95,608.05"/>
    </edge>
    <edge id=":2_4" function="internal">
        <lane id=":2_4_0" index="0" speed="13.89" length="16.10" shape="458.05,604.95 441.95,604.95"/>
    </edge>
    <edge id=":2_5" function="internal">
        <lane id=":2_5_0" index="0" speed="13.89" length="15.64" shape="458.05,601.65 453.81,601.04 450.77,599.22 448.96,596.19 448.35,591.95"/>
    </edge>
    <edge id=":2_6" function="internal">
        <lane id=":2_6_0" index="0" speed="13.89" length="5.00" shape="454.95,591.95 455.14,593.31 455.72,594.27 456.69,594.86 458.05,595.05"/>
    </edge>
    <edge id=":2_7" function="internal">
        <lane id=":2_7_0" index="0" speed="13.89" length="16.10" shape="454.95,591.95 454.95,608.05"/>
    </edge>
    <edge id=":2_8" function="internal">
        <lane id=":2_8_0" index="0" speed="13.89" length="15.64" shape="451.65,591.95 451.04,596.19 449.22,599.23 446.19,601.04 441.95,601.65"/>
    </edge>
    <edge id=":2_9" function="internal">
        <lane id=":2_9_0" index="0" speed="13.89" length="5.00" shape="441.95,595.05 443.31,594.86 444.27,594.27 444.86,593.31 445.05,591.95"/>
    </edge>
    <edge id=":2_10" function="internal">
        <lane id=":2_10_0" index="0" speed="13.89" length="16.10" shape="441.95,595.05 458.05,595.05"/>
    </edge>
    <edge id=":2_11" function="internal">
        <lane id=":2_11_0" index="0" speed="13.89" length="15.64" shape="441.95,598.35 446.19,598.96 449.23,600.78 451.04,603.81 451.65,608.05"/>
    </edge>
    <edge id=":5_0" function="internal">
        <lane id=":5_0_0" index="0" speed="13.89" length="5.00" shape="295.05,458.05 294.86,456.69 294.28,455.73 293.31,455.14 291.95,454.95"/>
    </edge>
    <edge id=":5_1" function="internal">
        <lane id=":5_1_0" index="0" speed="13.89" length="16.10" shape="295.05,458.05 295.05,441.95"/>
    </edge>
    <edge id=":5_2" function="internal">
        <lane id=":5_2_0" index="0" speed="13.89" length="15.64" shape="298.35,458.05 298.96,453.81 300.78,450.77 303.81,448.96 308.05,448.35"/>
    </edge>
    <edge id=":5_3" function="internal">
        <lane id=":5_3_0" index="0" speed="13.89" length="5.00" shape="308.05,454.95 306.69,455.14 305.73,455.72 305.14,456.69 304.95,458.05"/>
    </edge>
    <edge id=":5_4" function="internal">
        <lane id=":5_4_0" index="0" speed="13.89" length="16.10" shape="308.05,454.95 291.95,454.95"/>
    </edge>
    <edge id=":5_5" function="internal">
        <lane id=":5_5_0" index="0" speed="13.89" length="15.64" shape="308.05,451.65 303.81,451.04 300.77,449.22 298.96,446.19 298.35,441.95"/>
    </edge>
    <edge id=":5_6" function="internal">
        <lane id=":5_6_0" index="0" speed="13.89" length="5.00" shape="304.95,441.95 305.14,443.31 305.72,444.27 306.69,444.86 308.05,445.05"/>
    </edge>
    <edge id=":5_7" function="internal">
        <lane id=":5_7_0" index="0" speed="13.89" length="16.10" shape="304.95,441.95 304.95,458.05"/>
    </edge>
    <edge id=":5_8" function="internal">
        <lane id=":5_8_0" index="0" speed="13.89" length="15.64" shape="301.65,441.95 301.04,446.19 299.22,449.23 296.19,451.04 291.95,451.65"/>
    </edge>
    <edge id=":5_9" function="internal">
        <lane id=":5_9_0" index="0" speed="13.89" length="5.00" shape="291.95,445.05 293.31,444.86 294.27,444.28 294.86,443.31 295.05,441.95"/>
    </edge>
    <edge id=":5_10" function="internal">
        <lane id=":5_10_0" index="0" speed="13.89" length="16.10" shape="291.95,445.05 308.05,445.05"/>
    </edge>
    <edge id=":5_11" function="internal">
        <lane id=":5_11_0" index="0" speed="13.89" length="15.64" shape="291.95,448.35 296.19,448.96 299.23,450.78 301.04,453.81 301.65,458.05"/>
    </edge>
    <edge id=":6_0" function="internal">
        <lane id=":6_0_0" index="0" speed="13.89" length="5.00" shape="445.05,458.05 444.86,456.69 444.28,455.73 443.31,455.14 441.95,454.95"/>
    </edge>
    <edge id=":6_1" function="internal">
        <lane id=":6_1_0" index="0" speed="13.89" length="16.10" shape="445.05,458.05 445.05,441.95"/>
    </edge>
    <edge id=":6_2" function="internal">
        <lane id=":6_2_0" index="0" speed="13.89" length="15.64" shape="448.35,458.05 448.96,453.81 450.78,450.77 453.81,448.96 458.05,448.35"/>
    </edge>
    <edge id=":6_3" function="internal">
        <lane id=":6_3_0" index="0" speed="13.89" length="5.00" shape="458.05,454.95 456.69,455.14 455.73,455.72 455.14,456.69 454.95,458.05"/>
    </edge>
    <edge id=":6_4" function="internal">
        <lane id=":6_4_0" index="0" speed="13.89" length="16.10" shape="458.05,454.95 441.95,454.95"/>
    </edge>
    <edge id=":6_5" function="internal">
        <lane id=":6_5_0" index="0" speed="13.89" length="15.64" shape="458.05,451.65 453.81,451.04 450.77,449.22 448.96,446.19 448.35,441.95"/>
    </edge>
    <edge id=":6_6" function="internal">
        <lane id=":6_6_0" index="0" speed="13.89" length="5.00" shape="454.95,441.95 455.14,443.31 455.72,444.27 456.69,444.86 458.05,445.05"/>
    </edge>
    <edge id=":6_7" function="internal">
        <lane id=":6_7_0" index="0" speed="13.89" length="16.10" shape="454.95,441.95 454.95,458.05"/>
    </edge>
    <edge id=":6_8" function="internal">
        <lane id=":6_8_0" index="0" speed="13.89" length="15.64" shape="451.65,441.95 451.04,446.19 449.22,449.23 446.19,451.04 441.95,451.65"/>
    </edge>
    <edge id=":6_9" function="internal">
        <lane id=":6_9_0" index="0" speed="13.89" length="5.00" shape="441.95,445.05 443.31,444.86 444.27,444.28 444.86,443.31 445.05,441.95"/>
    </edge>
    <edge id=":6_10" function="internal">
        <lane id=":6_10_0" index="0" speed="13.89" length="16.10" shape="441.95,445.05 458.05,445.05"/>
    </edge>
    <edge id=":6_11" function="internal">
        <lane id=":6_11_0" index="0" speed="13.89" length="15.64" shape="441.95,448.35 446.19,448.96 449.23,450.78 451.04,453.81 451.65,458.05"/>
    </edge>

    <edge id="-h11" from="0" to="1" priority="1">
        <lane id="-h11_0" index="0" speed="13.89" length="141.95" shape="150.00,595.05 291.95,595.05"/>
        <lane id="-h11_1" index="1" speed="13.89" length="141.95" shape="150.00,598.35 291.95,598.35"/>
    </edge>
    <edge id="-h12" from="1" to="2" priority="1">
        <lane id="-h12_0" index="0" speed="13.89" length="133.90" shape="308.05,595.05 441.95,595.05"/>
        <lane id="-h12_1" index="1" speed="13.89" length="133.90" shape="308.05,598.35 441.95,598.35"/>
    </edge>
    <edge id="-h13" from="2" to="3" priority="1">
        <lane id="-h13_0" index="0" speed="13.89" length="141.95" shape="458.05,595.05 600.00,595.05"/>
        <lane id="-h13_1" index="1" speed="13.89" length="141.95" shape="458.05,598.35 600.00,598.35"/>
    </edge>
    <edge id="-h21" from="4" to="5" priority="1">
        <lane id="-h21_0" index="0" speed="13.89" length="141.95" shape="150.00,445.05 291.95,445.05"/>
        <lane id="-h21_1" index="1" speed="13.89" length="141.95" shape="150.00,448.35 291.95,448.35"/>
    </edge>
    <edge id="-h22" from="5" to="6" priority="1">
        <lane id="-h22_0" index="0" speed="13.89" length="133.90" shape="308.05,445.05 441.95,445.05"/>
        <lane id="-h22_1" index="1" speed="13.89" length="133.90" shape="308.05,448.35 441.95,448.35"/>
    </edge>
    <edge id="-h23" from="6" to="7" priority="1">
        <lane id="-h23_0" index="0" speed="13.89" length="141.95" shape="458.05,445.05 600.00,445.05"/>
        <lane id="-h23_1" index="1" speed="13.89" length="141.95" shape="458.05,448.35 600.00,448.35"/>
    </edge>
    <edge id="-v11" from="17" to="1" priority="1">
        <lane id="-v11_0" index="0" speed="13.89" length="141.95" shape="295.05,750.00 295.05,608.05"/>
        <lane id="-v11_1" index="1" speed="13.89" length="141.95" shape="298.35,750.00 298.35,608.05"/>
    </edge>
    <edge id="-v12" from="1" to="5" priority="1">
        <lane id="-v12_0" index="0" speed="13.89" length="133.90" shape="295.05,591.95 295.05,458.05"/>
        <lane id="-v12_1" index="1" speed="13.89" length="133.90" shape="298.35,591.95 298.35,458.05"/>
    </edge>
    <edge id="-v13" from="5" to="9" priority="1">
        <lane id="-v13_0" index="0" speed="13.89" length="141.95" shape="295.05,441.95 295.05,300.00"/>
        <lane id="-v13_1" index="1" speed="13.89" length="141.95" shape="298.35,441.95 298.35,300.00"/>
    </edge>
    <edge id="-v21" from="18" to="2" priority="1">
        <lane id="-v21_0" index="0" speed="13.89" length="141.95" shape="445.05,750.00 445.05,608.05"/>
        <lane id="-v21_1" index="1" speed="13.89" length="141.95" shape="448.35,750.00 448.35,608.05"/>
    </edge>
    <edge id="-v22" from="2" to="6" priority="1">
        <lane id="-v22_0" index="0" speed="13.89" length="133.90" shape="445.05,591.95 445.05,458.05"/>
        <lane id="-v22_1" index="1" speed="13.89" length="133.90" shape="448.35,591.95 448.35,458.05"/>
    </edge>
    <edge id="-v23" from="6" to="10" priority="1">
        <lane id="-v23_0" index="0" speed="13.89" length="141.95" shape="445.05,441.95 445.05,300.00"/>
        <lane id="-v23_1" index="1" speed="13.89" length="141.95" shape="448.35,441.95 448.35,300.00"/>
    </edge>
    <edge id="h11" from="1" to="0" priority="1">
        <lane id="h11_0" index="0" speed="13.89" length="141.95" shape="291.95,604.95 150.00,604.95"/>
        <lane id="h11_1" index="1" speed="13.89" length="141.95" shape="291.95,601.65 150.00,601.65"/>
    </edge>
    <edge id="h12" from="2" to="1" priority="1">
        <lane id="h12_0" index="0" speed="13.89" length="133.90" shape="441.95,604.95 308.05,604.95"/>
        <lane id="h12_1" index="1" speed="13.89" length="133.90" shape="441.95,601.65 308.05,601.65"/>
    </edge>
    <edge id="h13" from="3" to="2" priority="1">
        <lane id="h13_0" index="0" speed="13.89" length="141.95" shape="600.00,604.95 458.05,604.95"/>
        <lane id="h13_1" index="1" speed="13.89" length="141.95" shape="600.00,601.65 458.05,601.65"/>
    </edge>
    <edge id="h21" from="5" to="4" priority="1">
        <lane id="h21_0" index="0" speed="13.89" length="141.95" shape="291.95,454.95 150.00,454.95"/>
        <lane id="h21_1" index="1" speed="13.89" length="141.95" shape="291.95,451.65 150.00,451.65"/>
    </edge>
    <edge id="h22" from="6" to="5" priority="1">
        <lane id="h22_0" index="0" speed="13.89" length="133.90" shape="441.95,454.95 308.05,454.95"/>
        <lane id="h22_1" index="1" speed="13.89" length="133.90" shape="441.95,451.65 308.05,451.65"/>
    </edge>
    <edge id="h23" from="7" to="6" priority="1">
        <lane id="h23_0" index="0" speed="13.89" length="141.95" shape="600.00,454.95 458.05,454.95"/>
        <lane id="h23_1" index="1" speed="13.89" length="141.95" shape="600.00,451.65 458.05,451.65"/>
    </edge>
    <edge id="v11" from="1" to="17" priority="1">
        <lane id="v11_0" index="0" speed="13.89" length="141.95" shape="304.95,608.05 304.95,750.00"/>
        <lane id="v11_1" index="1" speed="13.89" length="141.95" shape="301.65,608.05 301.65,750.00"/>
    </edge>
    <edge id="v12" from="5" to="1" priority="1">
        <lane id="v12_0" index="0" speed="13.89" length="133.90" shape="304.95,458.05 304.95,591.95"/>
        <lane id="v12_1" index="1" speed="13.89" length="133.90" shape="301.65,458.05 301.65,591.95"/>
    </edge>
    <edge id="v13" from="9" to="5" priority="1">
        <lane id="v13_0" index="0" speed="13.89" length="141.95" shape="304.95,300.00 304.95,441.95"/>
        <lane id="v13_1" index="1" speed="13.89" length="141.95" shape="301.65,300.00 301.65,441.95"/>
    </edge>
    <edge id="v21" from="2" to="18" priority="1">
        <lane id="v21_0" index="0" speed="13.89" length="141.95" shape="454.95,608.05 454.95,750.00"/>
        <lane id="v21_1" index="1" speed="13.89" length="141.95" shape="451.65,608.05 451.65,750.00"/>
    </edge>
    <edge id="v22" from="6" to="2" priority="1">
        <lane id="v22_0" index="0" speed="13.89" length="133.90" shape="454.95,458.05 454.95,591.95"/>
        <lane id="v22_1" index="1" speed="13.89" length="133.90" shape="451.65,458.05 451.65,591.95"/>
    </edge>
    <edge id="v23" from="10" to="6" priority="1">
        <lane id="v23_0" index="0" speed="13.89" length="141.95" shape="454.95,300.00 454.95,441.95"/>
        <lane id="v23_1" index="1" speed="13.89" length="141.95" shape="451.65,300.00 451.65,441.95"/>
    </edge>

    <tlLogic id="1" type="static" programID="0" offset="0">
        <phase duration="33" state="GGrrrrGGrrrr"/>
        <phase duration="3" state="yyrrrryyrrrr"/>
        <phase duration="6" state="rrGrrrrrGrrr"/>
        <phase duration="3" state="rryrrrrryrrr"/>
        <phase duration="33" state="rrrGGrrrrGGr"/>
        <phase duration="3" state="rrryyrrrryyr"/>
        <phase duration="6" state="rrrrrGrrrrrG"/>
        <phase duration="3" state="rrrrryrrrrry"/>
    </tlLogic>
    <tlLogic id="2" type="static" programID="0" offset="0">
        <phase duration="33" state="GGrrrrGGrrrr"/>
        <phase duration="3" state="yyrrrryyrrrr"/>
        <phase duration="6" state="rrGrrrrrGrrr"/>
        <phase duration="3" state="rryrrrrryrrr"/>
        <phase duration="33" state="rrrGGrrrrGGr"/>
        <phase duration="3" state="rrryyrrrryyr"/>
        <phase duration="6" state="rrrrrGrrrrrG"/>
        <phase duration="3" state="rrrrryrrrrry"/>
    </tlLogic>
    <tlLogic id="5" type="static" programID="0" offset="0">
        <phase duration="33" state="GGrrrrGGrrrr"/>
        <phase duration="3" state="yyrrrryyrrrr"/>
        <phase duration="6" state="rrGrrrrrGrrr"/>
        <phase duration="3" state="rryrrrrryrrr"/>
        <phase duration="33" state="rrrGGrrrrGGr"/>
        <phase duration="3" state="rrryyrrrryyr"/>
        <phase duration="6" state="rrrrrGrrrrrG"/>
        <phase duration="3" state="rrrrryrrrrry"/>
    </tlLogic>
    <tlLogic id="6" type="static" programID="0" offset="0">
        <phase duration="33" state="GGrrrrGGrrrr"/>
        <phase duration="3" state="yyrrrryyrrrr"/>
        <phase duration="6" state="rrGrrrrrGrrr"/>
        <phase duration="3" state="rryrrrrryrrr"/>
        <phase duration="33" state="rrrGGrrrrGGr"/>
        <phase duration="3" state="rrryyrrrryyr"/>
        <phase duration="6" state="rrrrrGrrrrrG"/>
        <phase duration="3" state="rrrrryrrrrry"/>
    </tlLogic>

    <junction id="0" type="dead_end" x="150.00" y="600.00" incLanes="h11_0 h11_1" intLanes="" shape="150.00,599.95 150.00,606.55 150.00,600.05"/>
    <junction id="1" type="traffic_light" x="300.00" y="600.00" incLanes="-v11_0 -v11_1 h12_0 h12_1 v12_0 v12_1 -h11_0 -h11_1" intLanes=":1_0_0 :1_1_0 :1_2_0 :1_3_0 :1_4_0 :1_5_0 :1_6_0 :1_7_0 :1_8_0 :1_9_0 :1_10_0 :1_11_0" shape="293.45,608.05 306.55,608.05 308.05,606.55 308.05,593.45 306.55,591.95 293.45,591.95 291.95,593.45 291.95,606.55">
        <request index="0" response="000000000000" foes="000100010000" cont="0"/>
        <request index="1" response="000000000000" foes="111100110000" cont="0"/>
        <request index="2" response="000011000000" foes="110011110000" cont="0"/>
        <request index="3" response="000010000000" foes="100010000000" cont="0"/>
        <request index="4" response="000110000111" foes="100110000111" cont="0"/>
        <request index="5" response="011110000110" foes="011110000110" cont="0"/>
        <request index="6" response="000000000000" foes="010000000100" cont="0"/>
        <request index="7" response="000000000000" foes="110000111100" cont="0"/>
        <request index="8" response="000000000011" foes="110000110011" cont="0"/>
        <request index="9" response="000000000010" foes="000000100010" cont="0"/>
        <request index="10" response="000111000110" foes="000111100110" cont="0"/>
        <request index="11" response="000110011110" foes="000110011110" cont="0"/>
    </junction>
    <junction id="10" type="dead_end" x="450.00" y="300.00" incLanes="-v23_0 -v23_1" intLanes="" shape="450.05,300.00 443.45,300.00 449.95,300.00"/>
    <junction id="17" type="dead_end" x="300.00" y="750.00" incLanes="v11_0 v11_1" intLanes="" shape="299.95,750.00 306.55,750.00 300.05,750.00"/>
    <junction id="18" type="dead_end" x="450.00" y="750.00" incLanes="v21_0 v21_1" intLanes="" shape="449.95,750.00 456.55,750.00 450.05,750.00"/>
    <junction id="2" type="traffic_light" x="450.00" y="600.00" incLanes="-v21_0 -v21_1 h13_0 h13_1 v22_0 v22_1 -h12_0 -h12_1" intLanes=":2_0_0 :2_1_0 :2_2_0 :2_3_0 :2_4_0 :2_5_0 :2_6_0 :2_7_0 :2_8_0 :2_9_0 :2_10_0 :2_11_0" shape="443.45,608.05 456.55,608.05 458.05,606.55 458.05,593.45 456.55,591.95 443.45,591.95 441.95,593.45 441.95,606.55">
        <request index="0" response="000000000000" foes="000100010000" cont="0"/>
        <request index="1" response="000000000000" foes="111100110000" cont="0"/>
        <request index="2" response="000011000000" foes="110011110000" cont="0"/>
        <request index="3" response="000010000000" foes="100010000000" cont="0"/>
        <request index="4" response="000110000111" foes="100110000111" cont="0"/>
        <request index="5" response="011110000110" foes="011110000110" cont="0"/>
        <request index="6" response="000000000000" foes="010000000100" cont="0"/>
        <request index="7" response="000000000000" foes="110000111100" cont="0"/>
        <request index="8" response="000000000011" foes="110000110011" cont="0"/>
        <request index="9" response="000000000010" foes="000000100010" cont="0"/>
        <request index="10" response="000111000110" foes="000111100110" cont="0"/>
        <request index="11" response="000110011110" foes="000110011110" cont="0"/>
    </junction>
    <junction id="3" type="dead_end" x="600.00" y="600.00" incLanes="-h13_0 -h13_1" intLanes="" shape="600.00,600.05 600.00,593.45 600.00,599.95"/>
    <junction id="4" type="dead_end" x="150.00" y="450.00" incLanes="h21_0 h21_1" intLanes="" shape="150.00,449.95 150.00,456.55 150.00,450.05"/>
    <junction id="5" type="traffic_light" x="300.00" y="450.00" incLanes="-v12_0 -v12_1 h22_0 h22_1 v13_0 v13_1 -h21_0 -h21_1" intLanes=":5_0_0 :5_1_0 :5_2_0 :5_3_0 :5_4_0 :5_5_0 :5_6_0 :5_7_0 :5_8_0 :5_9_0 :5_10_0 :5_11_0" shape="293.45,458.05 306.55,458.05 308.05,456.55 308.05,443.45 306.55,441.95 293.45,441.95 291.95,443.45 291.95,456.55">
        <request index="0" response="000000000000" foes="000100010000" cont="0"/>
        <request index="1" response="000000000000" foes="111100110000" cont="0"/>
        <request index="2" response="000011000000" foes="110011110000" cont="0"/>
        <request index="3" response="000010000000" foes="100010000000" cont="0"/>
        <request index="4" response="000110000111" foes="100110000111" cont="0"/>
        <request index="5" response="011110000110" foes="011110000110" cont="0"/>
        <request index="6" response="000000000000" foes="010000000100" cont="0"/>
        <request index="7" response="000000000000" foes="110000111100" cont="0"/>
        <request index="8" response="000000000011" foes="110000110011" cont="0"/>
        <request index="9" response="000000000010" foes="000000100010" cont="0"/>
        <request index="10" response="000111000110" foes="000111100110" cont="0"/>
        <request index="11" response="000110011110" foes="000110011110" cont="0"/>
    </junction>
    <junction id="6" type="traffic_light" x="450.00" y="450.00" incLanes="-v22_0 -v22_1 h23_0 h23_1 v23_0 v23_1 -h22_0 -h22_1" intLanes=":6_0_0 :6_1_0 :6_2_0 :6_3_0 :6_4_0 :6_5_0 :6_6_0 :6_7_0 :6_8_0 :6_9_0 :6_10_0 :6_11_0" shape="443.45,458.05 456.55,458.05 458.05,456.55 458.05,443.45 456.55,441.95 443.45,441.95 441.95,443.45 441.95,456.55">
        <request index="0" response="000000000000" foes="000100010000" cont="0"/>
        <request index="1" response="000000000000" foes="111100110000" cont="0"/>
        <request index="2" response="000011000000" foes="110011110000" cont="0"/>
        <request index="3" response="000010000000" foes="100010000000" cont="0"/>
        <request index="4" response="000110000111" foes="100110000111" cont="0"/>
        <request index="5" response="011110000110" foes="011110000110" cont="0"/>
        <request index="6" response="000000000000" foes="010000000100" cont="0"/>
        <request index="7" response="000000000000" foes="110000111100" cont="0"/>
        <request index="8" response="000000000011" foes="110000110011" cont="0"/>
        <request index="9" response="000000000010" foes="000000100010" cont="0"/>
        <request index="10" response="000111000110" foes="000111100110" cont="0"/>
        <request index="11" response="000110011110" foes="000110011110" cont="0"/>
    </junction>
    <junction id="7" type="dead_end" x="600.00" y="450.00" incLanes="-h23_0 -h23_1" intLanes="" shape="600.00,450.05 600.00,443.45 600.00,449.95"/>
    <junction id="9" type="dead_end" x="300.00" y="300.00" incLanes="-v13_0 -v13_1" intLanes="" shape="300.05,300.00 293.45,300.00 299.95,300.00"/>

    <connection from="-h11" to="-v12" fromLane="0" toLane="0" via=":1_9_0" tl="1" linkIndex="9" dir="r" state="o"/>
    <connection from="-h11" to="-h12" fromLane="0" toLane="0" via=":1_10_0" tl="1" linkIndex="10" dir="s" state="o"/>
    <connection from="-h11" to="v11" fromLane="1" toLane="1" via=":1_11_0" tl="1" linkIndex="11" dir="l" state="o"/>
    <connection from="-h12" to="-v22" fromLane="0" toLane="0" via=":2_9_0" tl="2" linkIndex="9" dir="r" state="o"/>
    <connection from="-h12" to="-h13" fromLane="0" toLane="0" via=":2_10_0" tl="2" linkIndex="10" dir="s" state="o"/>
    <connection from="-h12" to="v21" fromLane="1" toLane="1" via=":2_11_0" tl="2" linkIndex="11" dir="l" state="o"/>
    <connection from="-h21" to="-v13" fromLane="0" toLane="0" via=":5_9_0" tl="5" linkIndex="9" dir="r" state="o"/>
    <connection from="-h21" to="-h22" fromLane="0" toLane="0" via=":5_10_0" tl="5" linkIndex="10" dir="s" state="o"/>
    <connection from="-h21" to="v12" fromLane="1" toLane="1" via=":5_11_0" tl="5" linkIndex="11" dir="l" state="o"/>
    <connection from="-h22" to="-v23" fromLane="0" toLane="0" via=":6_9_0" tl="6" linkIndex="9" dir="r" state="o"/>
    <connection from="-h22" to="-h23" fromLane="0" toLane="0" via=":6_10_0" tl="6" linkIndex="10" dir="s" state="o"/>
    <connection from="-h22" to="v22" fromLane="1" toLane="1" via=":6_11_0" tl="6" linkIndex="11" dir="l" state="o"/>
    <connection from="-v11" to="h11" fromLane="0" toLane="0" via=":1_0_0" tl="1" linkIndex="0" dir="r" state="o"/>
    <connection from="-v11" to="-v12" fromLane="0" toLane="0" via=":1_1_0" tl="1" linkIndex="1" dir="s" state="o"/>
    <connection from="-v11" to="-h12" fromLane="1" toLane="1" via=":1_2_0" tl="1" linkIndex="2" dir="l" state="o"/>
    <connection from="-v12" to="h21" fromLane="0" toLane="0" via=":5_0_0" tl="5" linkIndex="0" dir="r" state="o"/>
    <connection from="-v12" to="-v13" fromLane="0" toLane="0" via=":5_1_0" tl="5" linkIndex="1" dir="s" state="o"/>
    <connection from="-v12" to="-h22" fromLane="1" toLane="1" via=":5_2_0" tl="5" linkIndex="2" dir="l" state="o"/>
    <connection from="-v21" to="h12" fromLane="0" toLane="0" via=":2_0_0" tl="2" linkIndex="0" dir="r" state="o"/>
    <connection from="-v21" to="-v22" fromLane="0" toLane="0" via=":2_1_0" tl="2" linkIndex="1" dir="s" state="o"/>
    <connection from="-v21" to="-h13" fromLane="1" toLane="1" via=":2_2_0" tl="2" linkIndex="2" dir="l" state="o"/>
    <connection from="-v22" to="h22" fromLane="0" toLane="0" via=":6_0_0" tl="6" linkIndex="0" dir="r" state="o"/>
    <connection from="-v22" to="-v23" fromLane="0" toLane="0" via=":6_1_0" tl="6" linkIndex="1" dir="s" state="o"/>
    <connection from="-v22" to="-h23" fromLane="1" toLane="1" via=":6_2_0" tl="6" linkIndex="2" dir="l" state="o"/>
    <connection from="h12" to="v11" fromLane="0" toLane="0" via=":1_3_0" tl="1" linkIndex="3" dir="r" state="o"/>
    <connection from="h12" to="h11" fromLane="0" toLane="0" via=":1_4_0" tl="1" linkIndex="4" dir="s" state="o"/>
    <connection from="h12" to="-v12" fromLane="1" toLane="1" via=":1_5_0" tl="1" linkIndex="5" dir="l" state="o"/>
    <connection from="h13" to="v21" fromLane="0" toLane="0" via=":2_3_0" tl="2" linkIndex="3" dir="r" state="o"/>
    <connection from="h13" to="h12" fromLane="0" toLane="0" via=":2_4_0" tl="2" linkIndex="4" dir="s" state="o"/>
    <connection from="h13" to="-v22" fromLane="1" toLane="1" via=":2_5_0" tl="2" linkIndex="5" dir="l" state="o"/>
    <connection from="h22" to="v12" fromLane="0" toLane="0" via=":5_3_0" tl="5" linkIndex="3" dir="r" state="o"/>
    <connection from="h22" to="h21" fromLane="0" toLane="0" via=":5_4_0" tl="5" linkIndex="4" dir="s" state="o"/>
    <connection from="h22" to="-v13" fromLane="1" toLane="1" via=":5_5_0" tl="5" linkIndex="5" dir="l" state="o"/>
    <connection from="h23" to="v22" fromLane="0" toLane="0" via=":6_3_0" tl="6" linkIndex="3" dir="r" state="o"/>
    <connection from="h23" to="h22" fromLane="0" toLane="0" via=":6_4_0" tl="6" linkIndex="4" dir="s" state="o"/>
    <connection from="h23" to="-v23" fromLane="1" toLane="1" via=":6_5_0" tl="6" linkIndex="5" dir="l" state="o"/>
    <connection from="v12" to="-h12" fromLane="0" toLane="0" via=":1_6_0" tl="1" linkIndex="6" dir="r" state="o"/>
    <connection from="v12" to="v11" fromLane="0" toLane="0" via=":1_7_0" tl="1" linkIndex="7" dir="s" state="o"/>
    <connection from="v12" to="h11" fromLane="1" toLane="1" via=":1_8_0" tl="1" linkIndex="8" dir="l" state="o"/>
    <connection from="v13" to="-h22" fromLane="0" toLane="0" via=":5_6_0" tl="5" linkIndex="6" dir="r" state="o"/>
    <connection from="v13" to="v12" fromLane="0" toLane="0" via=":5_7_0" tl="5" linkIndex="7" dir="s" state="o"/>
    <connection from="v13" to="h21" fromLane="1" toLane="1" via=":5_8_0" tl="5" linkIndex="8" dir="l" state="o"/>
    <connection from="v22" to="-h13" fromLane="0" toLane="0" via=":2_6_0" tl="2" linkIndex="6" dir="r" state="o"/>
    <connection from="v22" to="v21" fromLane="0" toLane="0" via=":2_7_0" tl="2" linkIndex="7" dir="s" state="o"/>
    <connection from="v22" to="h12" fromLane="1" toLane="1" via=":2_8_0" tl="2" linkIndex="8" dir="l" state="o"/>
    <connection from="v23" to="-h23" fromLane="0" toLane="0" via=":6_6_0" tl="6" linkIndex="6" dir="r" state="o"/>
    <connection from="v23" to="v22" fromLane="0" toLane="0" via=":6_7_0" tl="6" linkIndex="7" dir="s" state="o"/>
    <connection from="v23" to="h22" fromLane="1" toLane="1" via=":6_8_0" tl="6" linkIndex="8" dir="l" state="o"/>

    <connection from=":1_0" to="h11" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_1" to="-v12" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_2" to="-h12" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":1_3" to="v11" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_4" to="h11" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_5" to="-v12" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":1_6" to="-h12" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_7" to="v11" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_8" to="h11" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":1_9" to="-v12" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":1_10" to="-h12" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":1_11" to="v11" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":2_0" to="h12" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":2_1" to="-v22" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":2_2" to="-h13" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":2_3" to="v21" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":2_4" to="h12" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":2_5" to="-v22" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":2_6" to="-h13" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":2_7" to="v21" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":2_8" to="h12" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":2_9" to="-v22" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":2_10" to="-h13" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":2_11" to="v21" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":5_0" to="h21" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":5_1" to="-v13" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":5_2" to="-h22" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":5_3" to="v12" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":5_4" to="h21" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":5_5" to="-v13" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":5_6" to="-h22" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":5_7" to="v12" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":5_8" to="h21" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":5_9" to="-v13" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":5_10" to="-h22" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":5_11" to="v12" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":6_0" to="h22" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":6_1" to="-v23" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":6_2" to="-h23" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":6_3" to="v22" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":6_4" to="h22" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":6_5" to="-v23" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":6_6" to="-h23" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":6_7" to="v22" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":6_8" to="h22" fromLane="0" toLane="1" dir="l" state="M"/>
    <connection from=":6_9" to="-v23" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":6_10" to="-h23" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":6_11" to="v22" fromLane="0" toLane="1" dir="l" state="M"/>

</net>
