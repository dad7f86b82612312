<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Passthrough" guid="{5b1e8e59-0c55-4d0e-9d56-4c0ffee00003}"
    description="every output equals its input of the same type (direct feedthrough)"
    generationTool="robocosim tests" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Passthrough" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true"/>
  <TypeDefinitions>
    <SimpleType name="Colour">
      <Enumeration>
        <Item name="red" value="1"/>
        <Item name="green" value="2"/>
        <Item name="blue" value="3"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="real_in" valueReference="1" causality="input" variability="continuous"><Real start="1.5"/></ScalarVariable>
    <ScalarVariable name="real_out" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="int_in" valueReference="3" causality="input" variability="discrete"><Integer start="7"/></ScalarVariable>
    <ScalarVariable name="int_out" valueReference="4" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="enum_in" valueReference="5" causality="input" variability="discrete"><Enumeration declaredType="Colour" start="2"/></ScalarVariable>
    <ScalarVariable name="enum_out" valueReference="6" causality="output" variability="discrete" initial="calculated"><Enumeration declaredType="Colour"/></ScalarVariable>
    <ScalarVariable name="bool_in" valueReference="7" causality="input" variability="discrete"><Boolean start="true"/></ScalarVariable>
    <ScalarVariable name="bool_out" valueReference="8" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="string_in" valueReference="9" causality="input" variability="discrete"><String start="say &quot;hi&quot;, twice"/></ScalarVariable>
    <ScalarVariable name="string_out" valueReference="10" causality="output" variability="discrete" initial="calculated"><String/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="4" dependencies="3"/>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="10" dependencies="9"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1"/>
      <Unknown index="4" dependencies="3"/>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="10" dependencies="9"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
