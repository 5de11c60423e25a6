<!-- reading_room: a table and three chairs on a floor, diffuse and glossy materials, lit by
     the "room" sequence (the paper's reading_room scene). Boxes are scaled cubes; the legs, the
     vase and the bowl are triangle meshes (cylinder.ply, sphere.ply: mi_tspenv/render/meshes.py),
     not Mitsuba's analytic cylinder and sphere, whose Embree user geometry makes every ray of
     the scene about twice as slow in the LLVM variants (results/BENCH.md). Every $name has a
     <default> that mi.load_file(path, name=value) or scripts/render_seq.py can override. -->
<scene version="3.0.0">
    <default name="sequence" value="room"/>
    <default name="method" value="tsp"/>
    <default name="mode" value="lights"/>
    <default name="frame" value="0"/>
    <default name="env_res" value="128x64"/>
    <default name="integrator" value="manylights"/>
    <default name="spp" value="4"/>
    <default name="width" value="160"/>
    <default name="height" value="120"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="-2.6, 2.0, -3.2" target="0.1, 0.5, 0.1" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="tspenvmap" id="env">
        <string name="filename" value="$sequence"/>
        <integer name="frame" value="$frame"/>
        <string name="method" value="$method"/>
        <string name="mode" value="$mode"/>
        <string name="resolution" value="$env_res"/>
        <float name="scale" value="1"/>
    </emitter>

    <bsdf type="diffuse" id="floor">
        <rgb name="reflectance" value="0.45, 0.40, 0.34"/>
    </bsdf>
    <bsdf type="roughplastic" id="tabletop">
        <rgb name="diffuse_reflectance" value="0.35, 0.20, 0.10"/>
        <float name="alpha" value="0.06"/>
    </bsdf>
    <bsdf type="diffuse" id="wood">
        <rgb name="reflectance" value="0.30, 0.18, 0.09"/>
    </bsdf>
    <bsdf type="diffuse" id="chair">
        <rgb name="reflectance" value="0.55, 0.52, 0.45"/>
    </bsdf>
    <bsdf type="roughplastic" id="vase">
        <rgb name="diffuse_reflectance" value="0.05, 0.25, 0.20"/>
        <float name="alpha" value="0.03"/>
    </bsdf>
    <bsdf type="roughconductor" id="metal">
        <string name="material" value="Cu"/>
        <float name="alpha" value="0.1"/>
    </bsdf>

    <!-- floor -->
    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="4"/>
        </transform>
        <ref id="floor"/>
    </shape>

    <!-- table: a glossy top on four legs -->
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.8" y="0.025" z="0.45"/>
            <translate x="0" y="0.75" z="0"/>
        </transform>
        <ref id="tabletop"/>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.035" y="0.035" z="0.725"/><rotate x="1" angle="-90"/><translate x="-0.72" y="0" z="-0.37"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.035" y="0.035" z="0.725"/><rotate x="1" angle="-90"/><translate x="-0.72" y="0" z="0.37"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.035" y="0.035" z="0.725"/><rotate x="1" angle="-90"/><translate x="0.72" y="0" z="-0.37"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.035" y="0.035" z="0.725"/><rotate x="1" angle="-90"/><translate x="0.72" y="0" z="0.37"/></transform>
    </shape>
    <!-- chair at (-0.45, -0.85) -->
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.23" y="0.02" z="0.23"/>
            <translate x="-0.45" y="0.45" z="-0.85"/>
        </transform>
        <ref id="chair"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.23" y="0.25" z="0.02"/>
            <translate x="-0.45" y="0.72" z="-1.06"/>
        </transform>
        <ref id="chair"/>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="-0.65" y="0" z="-1.05"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="-0.65" y="0" z="-0.65"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="-0.25" y="0" z="-1.05"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="-0.25" y="0" z="-0.65"/></transform>
    </shape>
    <!-- chair at (0.45, 0.85) -->
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.23" y="0.02" z="0.23"/>
            <rotate y="1" angle="180"/>
            <translate x="0.45" y="0.45" z="0.85"/>
        </transform>
        <ref id="chair"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.23" y="0.25" z="0.02"/>
            <rotate y="1" angle="180"/>
            <translate x="0.45" y="0.72" z="1.06"/>
        </transform>
        <ref id="chair"/>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="0.65" y="0" z="1.05"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="0.65" y="0" z="0.65"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="0.25" y="0" z="1.05"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="0.25" y="0" z="0.65"/></transform>
    </shape>
    <!-- chair at (1.2, 0.1) -->
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.23" y="0.02" z="0.23"/>
            <rotate y="1" angle="-90"/>
            <translate x="1.2" y="0.45" z="0.1"/>
        </transform>
        <ref id="chair"/>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.23" y="0.25" z="0.02"/>
            <rotate y="1" angle="-90"/>
            <translate x="1.41" y="0.72" z="0.1"/>
        </transform>
        <ref id="chair"/>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="1.4" y="0" z="-0.1"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="1" y="0" z="-0.1"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="1.4" y="0" z="0.3"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="cylinder.ply"/> <ref id="wood"/>
        <transform name="to_world"><scale x="0.022" y="0.022" z="0.43"/><rotate x="1" angle="-90"/><translate x="1" y="0" z="0.3"/></transform>
    </shape>
    <!-- a glossy vase and a bowl on the table -->
    <shape type="ply">
        <string name="filename" value="sphere.ply"/> <ref id="vase"/>
        <transform name="to_world"><scale value="0.1"/><translate x="-0.3" y="0.9" z="0.1"/></transform>
    </shape>
    <shape type="ply">
        <string name="filename" value="sphere.ply"/> <ref id="metal"/>
        <transform name="to_world"><scale value="0.06"/><translate x="0.35" y="0.83" z="-0.1"/></transform>
    </shape>
</scene>
