<?xml version="1.0" encoding="UTF-8"?>
<!-- The toy FMU of tests/native_toy as FMI 3.0 Co-Simulation: y' = (u - y)/tau, y(0) = 0. -->
<fmiModelDescription
  fmiVersion="3.0"
  modelName="toy"
  description="First-order low-pass y' = (u - y)/tau, integrated exactly over each step; a test of the shared native FMI layer"
  instantiationToken="{a2fd2dcc-088f-401b-87e5-af577c4bea1d}"
  generationTool="hand-written (tests/native_toy)"
  variableNamingConvention="flat">

  <CoSimulation
    modelIdentifier="toy"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true"
    canSerializeFMUState="true"/>

  <UnitDefinitions>
    <Unit name="s">
      <BaseUnit s="1"/>
    </Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="information messages (fmi3SetDebugLogging switches them)"/>
    <Category name="logStatusWarning" description="warnings (always logged)"/>
    <Category name="logStatusError" description="errors (always logged)"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="3" stepSize="0.01"/>

  <ModelVariables>
    <Int32 name="fmi_status" valueReference="0" causality="local" variability="discrete"
      description="status of the last call: 0 OK, 3 Error"/>
    <Float64 name="tau" valueReference="1" causality="parameter" variability="fixed" unit="s" start="1"
      description="time constant, > 0"/>
    <Float64 name="gain" valueReference="2" causality="parameter" variability="tunable" start="1"
      description="y_gain = gain * y"/>
    <Int32 name="n" valueReference="3" causality="parameter" variability="fixed" min="0" start="0"
      description="a logEvents message every n steps (0: none)"/>
    <String name="label" valueReference="4" causality="parameter" variability="fixed"
      description="put in front of those messages">
      <Start value="toy"/>
    </String>
    <Float64 name="u" valueReference="5" causality="input" start="0" description="input"/>
    <Float64 name="y" valueReference="6" causality="output" initial="calculated" description="filter output"/>
    <Float64 name="y_gain" valueReference="7" causality="output" initial="calculated" description="gain * y"/>
    <Float64 name="time" valueReference="8" causality="independent" variability="continuous" unit="s"
      description="simulation time"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="6" dependencies=""/>
    <Output valueReference="7" dependencies=""/>
    <InitialUnknown valueReference="6" dependencies=""/>
    <InitialUnknown valueReference="7" dependencies="2"/>
  </ModelStructure>

</fmiModelDescription>
