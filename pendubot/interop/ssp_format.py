"""The SSP 1.0 archives we write and read: namespaces and names, the checks of validate_ssp (the schema, the inline
parameter sets, what libcosim needs beyond the schema), and reading SystemStructure.ssd.

Schema validation: fmpy's read_ssd validates SystemStructure.ssd against SystemStructureDescription.xsd, but
that schema admits the content of ssd:ParameterValues as lax xs:any (XML Schema 1.0 cannot say more), so the
inline ssv:ParameterSet would go unchecked; validate_ssp also validates each of them against
SystemStructureParameterValues.xsd.
"""
import zipfile

from lxml import etree

from pendubot.cosim.scenario import ScenarioError

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
PB_NS = "urn:pendubot-lqg:ssp-scenario:1"
NSMAP = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
OSP_ANNOTATION = "com.opensimulationplatform"
PB_ANNOTATION = "org.pendubot.scenario"
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
SETTABLE = ("parameter", "input")         # what libcosim's SSP loader applies (it warns about and skips the rest)
CONNECTOR_KINDS = ("input", "output", "parameter", "calculatedParameter")
CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String")   # libcosim aborts on Enumeration connectors


def qname(prefix, tag):
    return f"{{{NSMAP.get(prefix, PB_NS if prefix == 'pb' else prefix)}}}{tag}"


def validate_ssp(ssp_file):
    """Validate an .ssp archive: SystemStructure.ssd against the SSP 1.0 schema (fmpy.ssp.ssd.read_ssd, which
    raises on the first invalid document), and every inline ssv:ParameterSet against
    SystemStructureParameterValues.xsd (read_ssd does not: the SSD schema admits them as lax xs:any). Also checks
    what libcosim needs beyond the schema: the OSP FixedStepAlgorithm annotation and a type on every connector.
    Raises ScenarioError; returns fmpy's SystemStructureDescription."""
    from fmpy.ssp.ssd import read_ssd, validate_tree
    try:
        ssd = read_ssd(str(ssp_file), validate=True)
    except Exception as exc:
        raise ScenarioError(f"{ssp_file}: not a valid SSP 1.0 archive: {exc}") from None
    root = read_ssd_tree(ssp_file)
    for i, pset in enumerate(root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NSMAP)):
        try:
            validate_tree(etree.fromstring(etree.tostring(pset)), "SystemStructureParameterValues.xsd")
        except Exception as exc:
            raise ScenarioError(f"{ssp_file}: inline parameter set {pset.get('name')!r} is not a valid "
                                f"ssv:ParameterSet: {exc}") from None
    for connector in root.iterfind(".//ssd:Connector", NSMAP):
        if not any(connector.find(f"ssc:{t}", NSMAP) is not None for t in CONNECTOR_TYPES + ("Enumeration",)):
            raise ScenarioError(f"{ssp_file}: connector {connector.get('name')!r} has no type element "
                                "(ssc:Real, ssc:Integer, ...); libcosim requires one")
    if osp_step(root) is None:
        raise ScenarioError(f"{ssp_file}: no OSP FixedStepAlgorithm annotation (ssd:DefaultExperiment/"
                            "ssd:Annotations/ssc:Annotation type=\"com.opensimulationplatform\"); libcosim needs it")
    return ssd


def read_ssd_tree(ssp_file):
    with zipfile.ZipFile(ssp_file) as zf:
        return etree.fromstring(zf.read(SSD_NAME))


def osp_step(root):
    for ann in root.iterfind("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation", NSMAP):
        if ann.get("type") == OSP_ANNOTATION:
            algo = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NSMAP)
            if algo is not None and algo.get("baseStepSize") is not None:
                return float(algo.get("baseStepSize"))
    return None
